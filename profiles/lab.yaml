# The paper's cell (Ahn et al., "Dynamic Scoop-and-Flick Manipulation for Rapid Non-Prehensile High-Arc Object
# Transfer"). Numbers may be SI floats or unit strings; an angle must carry its unit (20 deg); flickctl works in SI.
# Frame: origin on the table at the flick point, x toward the buckets, z up.
name: lab

cell:
  bar:
    x: 60 cm                   # assumption: the paper gives only the bar's height; placed between flick point and bucket 1
    height: 50 cm              # paper, Sec. IV-C
    thickness: 2 cm            # assumption
  buckets:
    - name: bucket1
      range: 115 cm            # paper, Sec. IV-C
      opening_diameter: 18 cm  # assumption: two buckets 20 cm apart cannot be wider than that
      rim_height: 5 cm         # assumption: low trays on the table
    - name: bucket2
      range: 135 cm            # paper, Sec. IV-C
      opening_diameter: 18 cm
      rim_height: 5 cm

arm:
  max_speed: 1.5 m/s           # a UR-class arm's TCP; the paper ran up to 1.0 m/s (Table I)
  max_acceleration: 4 m/s^2
  follow_through: 0.2 s        # paper, Sec. IV-A
  approach_speed: 0.5 m/s      # the fingertip's speed into the object (the scoop), chosen from the measured scoop map
                               # (simulation/README.md): v0^2/(g*l) ~ 0.7 for l = 35 mm, where the impact's momentum
                               # m*v0 matches W*t_scoop (0.3 m/s: 0.26, a quasi-static wedge that jams); at 0.8 m/s the
                               # extension kicks the object ahead of the finger and a constant-speed carry loses it
  object_offset: 35 cm         # object's near edge to the flick point: room to reach bucket 2's ~1.3 m/s after a slow
                               # scoop (at 25 cm the arm reached only 1.05-1.2 m/s of 1.3 by the flick point)
  start_gap: 3 cm              # fingertip edge to the object's near edge at the start (arm already at approach speed)

finger:
  geometry:                    # links of the lab's public five-bar fingers (about 50 mm and 35 mm, ~100 mm tip)
    proximal: 50 mm
    distal: 40 mm              # elbow to the L's inner corner; with the blade a 110 mm tip
    blade_length: 70 mm        # as long as the 70 mm discs: a scooped disc lies on the blade, not on its edge
    blade_angle: -17 deg       # alpha_s(alpha_i) = 30.5-45.2 deg (paper 29.7-43.3 deg); at -10 deg (28.6-42.5 deg) the
                               # flicks came out too flat: none reached the paper's H = R = 30-50 cm (Table I rows 1-3)
    blade_thickness: 3.5 mm    # a 1.5 mm blade plus pybullet's 1 mm link collision margin on each side
    width: 50 mm
    wall_height: 20 mm
    link_mass: 20 g
    distal_mass: 30 g
  delta_i: 83 deg              # paper, Sec. III-A
  delta_s: 25 deg
  delta_f: 25 deg
  alpha_i_range: [20 deg, 40 deg]
  alpha_f_range: [-10 deg, 5 deg]
  gains:
    p_low: 12 Nm/rad           # paper: 12, raised to 48 past (alpha_s, delta_s)
    p_high: 48 Nm/rad
    d: 0.6 Nm s/rad
  torque_limit: 0.475 Nm       # T-Motor GB54-2, Kt ~0.04 Nm/A: a ~12 A peak for the ~0.1 s flick (ODrive current_lim)
  rotor_inertia: 1.6e-4        # kg m^2, assumption: GB54-2 outrunner rotor with hub and crank; keeps the explicit 4 kHz PD stable
  sensor:
    window_min: 4 mm           # paper, Sec. II-B
    window_max: 11 mm
    sponge_thickness: 7 mm
    height: 6 mm

contact:
  table_friction: 0.6          # assumption: 3D-printed PLA on a laminate bench, dry polymer on polymer (~0.3-0.6); the
                               # grippy end, first chosen when the slow (0.3 m/s) scoop needed the far edge to grip. The
                               # 0.5 m/s scoop was mapped at 0.4 and 0.8 too (simulation/README.md)
  finger_friction: 0.3         # assumption: a smooth (polished aluminium or PTFE-taped) blade against PLA
                               # Eq. (1)'s pre-check (flickctl/domain/scoop.py) uses this blade friction as it is, not a value
                               # refitted to the plant: tan(alpha*) = 1/0.3, alpha* = 73 deg (simulation/README.md)
  restitution: 0.0

objects:
  disc14:                      # training object, 3D-printed 70 x 16 mm at 14 g (Sec. III-A)
    shape: disc
    diameter: 70 mm
    thickness: 16 mm
    chamfer: 3 mm
    mass: 14 g
    trained: true
    description: 3D-printed 70x16 mm, 14 g (training set)
  disc24:                      # training object; also Table II column 1 (3D-printed, used for training)
    shape: disc
    diameter: 70 mm
    thickness: 16 mm
    chamfer: 3 mm
    mass: 24 g
    trained: true
    description: 3D-printed 70x16 mm, 24 g (training set; Table II column 1)
  disc33:                      # training object, 33 g
    shape: disc
    diameter: 70 mm
    thickness: 16 mm
    chamfer: 3 mm
    mass: 33 g
    trained: true
    description: 3D-printed 70x16 mm, 33 g (training set)
  disc43:                      # training object, 43 g
    shape: disc
    diameter: 70 mm
    thickness: 16 mm
    chamfer: 3 mm
    mass: 43 g
    trained: true
    description: 3D-printed 70x16 mm, 43 g (training set)
  disc35:                      # Table II column 2: 3D-printed 70 x 16 mm, 35 g, not used for training
    shape: disc
    diameter: 70 mm
    thickness: 16 mm
    chamfer: 3 mm
    mass: 35 g
    description: 3D-printed 70x16 mm, 35 g (Table II column 2)
  thin19:                      # Table II column 3: 3D-printed 82 x 8 mm, 19 g
    shape: disc
    diameter: 82 mm
    thickness: 8 mm
    chamfer: 2 mm
    mass: 19 g
    description: 3D-printed 82x8 mm, 19 g (Table II column 3)
  pcb1:                        # Table II column 4: PCB 1, 84 x 12 mm, 21 g (assumption: a square panel)
    shape: box
    length: 84 mm
    width: 84 mm
    thickness: 12 mm
    chamfer: 2 mm
    mass: 21 g
    drag_coefficient: 1.1
    description: PCB panel 84x12 mm, 21 g (Table II column 4)
  pcb2:                        # Table II column 5: PCB 2, 84 x 13 mm, 28 g (assumption: a square panel)
    shape: box
    length: 84 mm
    width: 84 mm
    thickness: 13 mm
    chamfer: 2 mm
    mass: 28 g
    drag_coefficient: 1.1
    description: PCB panel 84x13 mm, 28 g (Table II column 5)
  nut27:                       # Table II column 6: 70 x 16 mm, 27 g with a nut attached off-centre
    shape: disc
    diameter: 70 mm
    thickness: 16 mm
    chamfer: 3 mm
    mass: 27 g
    com_offset: [2.8 mm, 0 mm]  # a stated nut: M6 hex nut with washer (DIN 934 + 125, ~3 g) on the 24 g disc, its
                               # centre 25 mm from the disc's: 3 g x 25 mm / 27 g = 2.8 mm (the paper: "point mass
                               # (nut) attached off-center"). Its direction is random per trial (NoiseSpec.random_spin:
                               # an operator puts the disc down turned any way); the nut's 1.2 mm height offset of
                               # the COM (on the top face) is not modelled
    description: 3D-printed 70x16 mm, 27 g, nut off-centre (Table II column 6)
  carton:                      # Table II column 7: carton box 118 x 10 mm, 23 g (assumption: 118 x 80 mm face)
    shape: box
    length: 80 mm              # placed with its 118 mm side across the finger, because its centre of mass must lie over
    width: 118 mm              # the 70 mm blade: lengthwise it would sit 7 + 59 = 66 mm from the wall, at the blade's edge
    thickness: 10 mm
    chamfer: 2 mm
    mass: 23 g
    drag_coefficient: 1.2
    description: carton box 118x10 mm, 23 g (Table II column 7)

planner:
  bar_clearance_margin: 9 cm   # target apex 0.59 m for the 0.50 m bar
  # The paper's rule: the target range equals the target height (Sec. IV-C); step 2's arm speed takes the flight
  # from there to the bucket.
  range_rule: equal_height
  model: ../calibration/lab/model.json # planner step 1, relative to this file (flickctl calibrate train)
