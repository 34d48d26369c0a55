# Hardware of the lab cell, read by flickctl.hardware.config.load_hardware (`--hardware FILE`, default this file).
# Units as in profiles: SI floats or unit strings.
can:
  interface: socketcan         # python-can interface; the emulator uses `virtual`
  channel: can0
  bitrate: 1000000
motors:                        # the finger's two ODrive axes (CAN Simple, firmware 0.6)
  - name: proximal             # motor 1: theta1, the proximal link
    node_id: 0
    direction: 1               # +1: encoder turns increase with theta1
    offset: 0 deg              # theta1 when the encoder reads 0 turns (set by the index/homing calibration)
  - name: crank                # motor 2: theta2, the crank (the distal link stays parallel to it)
    node_id: 1
    direction: 1
    offset: 0 deg
torque_constant: 0.04          # N m/A, T-Motor GB54-2 (current limit = torque limit / Kt)
arm:
  kind: ur_rtde
  host: ur-arm.local           # the UR controller's address on the cell network
  frequency: 500 Hz
  watchdog_frequency: 125 Hz   # RTDE watchdog: no command for 8 ms (4 periods) and the arm stops itself
  x_axis: [1.0, 0.0, 0.0]      # robot-base direction that is the flick frame's +x
  x_origin: [0.0, 0.0, 0.0]    # base-frame TCP position [m] that is flick-frame x = 0
sensor:
  port: /dev/ttyACM0           # IR proximity sensor, 115200 baud (frame in hardware/README.md)
  baudrate: 115200
  stale_after: 5 ms
limits:
  motor_velocity: 60 rad/s     # |omega| sent as the ODrive velocity limit
  torque: 0.475 Nm             # motor torque limit (<= the profile's finger.torque_limit)
  kp_max: 48 Nm/rad            # largest P gain the port sends
  kd_max: 0.6 Nm s/rad         # largest D gain the port sends
  tcp_x: [-0.6, 0.6]           # TCP workspace along x in the flick frame (m)
watchdog:
  encoder_timeout_periods: 3   # no encoder frame for this many 2 ms periods -> safe stop
  sensor_stale_periods: 3      # IR sensor silent this long -> safe stop
  arm_stale_periods: 3         # the UR controller's timestamp frozen this long -> safe stop
  odrive_timeout: 20 ms        # ODrive watchdog: set on each drive (hardware/README.md), fed by every setpoint
  deadline_factor: 1.5         # a period longer than 1.5 x 2 ms is a missed deadline
  max_missed_deadlines: 5      # more missed deadlines than this in one throw -> safe stop
realtime:                      # the host's scheduling of the control threads (hardware/README.md, flickctl/hardware/realtime.py)
  policy: fifo                 # SCHED_FIFO for the loop, the arm's I/O thread one above, ur_rtde's receive threads two above; none: OS default
  priority: 80                 # 1-98 (the I/O thread at 81, ur_rtde's threads at 82)
  spin: 0.3 ms                 # the last 0.3 ms of each wait for the controller's next package busy-polled, not slept
  cpus:                        # sched_setaffinity; omit a part (or the block) for any CPU
    host: [0]                  # the control loop, the arm's I/O thread, ur_rtde's threads (emulated: + fake UR, drives)
    world: [1]                 # emulated cell only: its world process (the pybullet plant); ignored on a real cell
  keep_awake: false            # true: a SCHED_IDLE poller on each CPU above, so a CPU never idles between periods. Off:
                               # on this VM it helped one process alone but slowed the emulated world 2-5x with both
                               # vCPUs polled (5 of 5 quiet runs aborted; off: 0.07-0.11 % missed; hardware/README.md)
