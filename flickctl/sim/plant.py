"""The pybullet plant of the scoop-and-flick cell: an adapter of :class:`flickctl.domain.port.Backend`.

World frame = the flick frame: origin on the table top at the flick point, x toward the buckets, z up.

Bodies (each a pybullet body in one private ``BulletClient(p.DIRECT)``):
- the table (a static box whose top is z = 0), the bar and the buckets, from the profile;
- the arm and finger as one multibody: a fixed base at the TCP height, a prismatic carriage along x (the arm's
  horizontal TCP motion, velocity-controlled with the profile's acceleration limit), and the finger as the
  *equivalent serial 2R chain* of the parallelogram five-bar: joint 1 is motor 1's angle θ1 (proximal link), joint 2
  is the relative angle θ2 − θ1 = δ at the elbow. The parallelogram keeps the distal link parallel to motor 2's crank,
  so the fingertip moves exactly as the five-bar's; motor torques map to joint torques by virtual work,
  Q1 = τ1 + τ2, Q2 = τ2, and each rotor's inertia is added to the link whose absolute angle it turns with
  (motor 1 -> proximal link, motor 2 -> distal link). The crank and coupler are light and not modelled as bodies.
- the fingertip: an L of a blade and a wall with a rigid 7 mm sponge block, all on the distal link. Link collision
  margins cannot be changed in pybullet 3.2.7, so the blade keeps the default margin; its stated thickness includes it.
- the object: a chamfered convex hull (disc or box) as a base body, whose collision margin can be set, with its
  centre of mass shifted by the catalog's offset.

Motors are torque-driven (default motors disabled); the PD law runs at the physics rate, as a motor driver's firmware
does, with the torque limit of the profile. Air drag on the object is applied every step from its attitude.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..domain.ballistics import AIR_DENSITY
from ..domain.kinematics import FiveBarKinematics
from ..domain.port import CONTROL_PERIOD, Backend, CellState, Command, ThrowSetup
from ..domain.profile import ObjectSpec, Profile
from ..errors import BackendError
from .noise import NoiseModel, NoiseSample

FIDELITIES = ("reference", "fast")

#: the gravity the plant's world is given (``reset``: setGravity(0, 0, -9.81)); the fast plant's coarse flight
#: integrates the same
GRAVITY = 9.81

#: a field that says how much of the plant's physics runs, not what it computes where it runs (issue 18): the
#: flick key leaves these out (``flickctl.services.calibration.modelfile.plant_fields``)
_STEPPING = {"flick_key": False}


@dataclass(frozen=True)
class PlantSettings:
    """How the plant is built and stepped. ``reference()`` is the ground truth; ``fast()`` runs the same physics
    with the same step and solver wherever a contact decides the outcome, and less of it elsewhere (multi-rate
    stepping, issue 18): believed only as far as ``bench/fidelity.py`` shows it equal to the reference."""

    physics_dt: float = 1.0 / 4000.0
    solver_iterations: int = 100
    drag: bool = True
    object_margin: float = 0.0003
    blade_margin: float = 0.0002
    obstacles: bool = True  # the bar and the buckets; False is the open table of the calibration flicks
    arm_mass: float = 5.0
    arm_force: float = 2000.0
    # --- multi-rate stepping (fast only; the reference steps every body at physics_dt with the full solver) ---
    fidelity: str = field(default="reference", metadata=_STEPPING)
    #: solver iterations while the carry is quasi-static (object at rest on the finger, command steady); 0: full
    quasi_static_iterations: int = field(default=0, metadata=_STEPPING)
    #: the object has left the finger for good after this long without contact (and moving away): the finger and
    #: the arm leave the simulation; 0: never
    detach_after: float = field(default=0.0, metadata=_STEPPING)
    #: the object flying alone takes one step per control period while farther than this (plus a period's travel)
    #: from the table, the bar and the buckets; the fine step resumes for the landing
    landing_margin: float = field(default=0.01, metadata=_STEPPING)
    #: the bar and the buckets stay out of the world until the object leaves the finger (or comes within
    #: ``OBSTACLE_REACH`` of one): the finger cannot reach them, and a body nothing touches changes nothing in
    #: pybullet's step (the approach, scoop and carry are bit-identical without them) but costs it time
    defer_obstacles: bool = field(default=False, metadata=_STEPPING)

    @classmethod
    def reference(cls, **kw) -> PlantSettings:
        """Today's plant, the ground truth: every body at 1/4000 s with 100 solver iterations throughout."""
        return cls(**kw)

    @classmethod
    def fast(cls, **kw) -> PlantSettings:
        """Multi-rate stepping: every body at 1/4000 s with the full solver until the object has left the finger
        for good (no contact for 20 ms, clear of it and moving away); then the finger and the arm leave the
        simulation and the object flies alone with the bar and the buckets, one step per control period, until it
        nears one of them, where the 1/4000 s steps resume for the landing.

        The carry keeps the full solver: cutting it to 20 or 50 iterations while the object rests on the blade
        (``quasi_static_iterations``) moved landings by up to 10 mm and 4 mm on the tuning seeds for no measurable
        gain in speed (the collision detection under it costs 45-65 us a step whatever the solver does), so it is
        left out (simulation/README.md, "The fast plant")."""
        return cls(fidelity="fast", detach_after=0.020, defer_obstacles=True, **kw)

    @classmethod
    def named(cls, fidelity: str, **kw) -> PlantSettings:
        """The settings of the fidelity called ``fidelity`` (``reference`` or ``fast``)."""
        if fidelity == "reference":
            return cls.reference(**kw)
        if fidelity == "fast":
            return cls.fast(**kw)
        raise BackendError(f"unknown fidelity {fidelity!r}; choose one of {', '.join(FIDELITIES)}",
                           field="--fidelity")

    @property
    def multirate(self) -> bool:
        return self.quasi_static_iterations > 0 or self.detach_after > 0.0 or self.defer_obstacles


@dataclass
class FlightRecord:
    """What the plant saw of the object: samples every physics step after release, contact events."""

    release_t: float | None = None
    landing_t: float | None = None
    landing_body: str | None = None
    landing_pos: tuple[float, float, float] | None = None
    samples: list[tuple[float, float, float, float]] = field(default_factory=list)  # (t, x, y, z) of the COM
    max_z: float = -math.inf
    last_finger_contact_t: float | None = None


@contextlib.contextmanager
def _quiet_stdout():
    """Send file descriptors 1 and 2 to /dev/null for the duration (C-level prints bypass sys.stdout/stderr)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        for fd, old in ((1, saved[0]), (2, saved[1])):
            os.dup2(old, fd)
            os.close(old)


class BulletPlant(Backend):
    name = "sim"
    flight: FlightRecord  # the port's ``flight``: the plant always sees the object

    def __init__(self, profile: Profile, settings: PlantSettings | None = None, noise: NoiseModel | None = None):
        self.profile = profile
        self.settings = settings or PlantSettings()
        self.noise = noise or NoiseModel.none()
        self.kin = FiveBarKinematics.from_finger(profile.finger)
        # pybullet ships no type information: its client and module are Any (None until connect)
        self._client: Any = None
        self._p: Any = None
        self._substeps = max(1, round(CONTROL_PERIOD / self.settings.physics_dt))
        self.flight = FlightRecord()
        self._detached: dict | None = None
        #: objects built in place of the profile's of the same name (a campaign cell's ``world:`` override, issue 17:
        #: the simulated object differs from the catalog the planner and the controller read); name -> spec
        self.world_objects: dict[str, ObjectSpec] = {}

    # ----------------------------------------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._client is not None

    def connect(self) -> None:
        if self._client is not None:
            return
        with _quiet_stdout():  # pybullet's C code prints its build time and argv to stdout (it would spoil --json)
            try:
                import pybullet as p
                from pybullet_utils.bullet_client import BulletClient
            except ImportError as e:  # pragma: no cover - pybullet is a core dependency
                raise BackendError(f"pybullet is not installed ({e}); pip install pybullet") from None
            self._p = p
            self._client = BulletClient(connection_mode=p.DIRECT)

    def disconnect(self) -> None:
        if self._client is None:
            return
        try:
            self._client.disconnect()
        finally:
            self._client = None

    # ----------------------------------------------------------------------------------------------------------
    def reset(self, setup: ThrowSetup) -> CellState:
        if self._client is None:
            self.connect()
        c = self._client
        s = self.settings
        c.resetSimulation()
        c.setPhysicsEngineParameter(
            fixedTimeStep=s.physics_dt,
            numSolverIterations=s.solver_iterations,
            deterministicOverlappingPairs=1,
            numSubSteps=0,
        )
        c.setGravity(0, 0, -9.81)
        self.setup = setup
        self.obj_spec: ObjectSpec = self.world_objects.get(setup.object_name) or self.profile.object(setup.object_name)
        self.ns: NoiseSample = self.noise.sample(setup.seed)
        self._rng = np.random.default_rng([setup.seed, 7])
        self.t = 0.0
        self.clips = []
        self.flight = FlightRecord()
        self._build_static()
        self._build_finger(setup)
        self._build_object(setup)
        self._cmd = Command(0.0, setup.start_motor_pos, self.profile.finger.gains.p_low, self.profile.finger.gains.d)
        self._arm_v_cmd = setup.tcp_v0
        self._bind_hot_calls()
        self._last_torque = (0.0, 0.0)
        self._prox_queue: list[float | None] = []
        # multi-rate stepping (fast fidelity): the state it keeps between control periods
        self._contacts: set[int] = set()
        self._iterations = s.solver_iterations
        self._steady: tuple[Any, int] = (None, 0)  # (the command's setpoint and gains, periods it has held)
        #: control periods stepped in each mode since reset (full solver, quasi-static, object alone coarse/fine)
        self.periods = {"full": 0, "quasi_static": 0, "alone_coarse": 0, "alone_fine": 0}
        self._detached = None  # the finger's and the arm's state once they left the simulation
        self._obstacles_out: list[list[float]] | None = None  # the deferred obstacles' boxes while out
        if s.defer_obstacles and s.obstacles:
            self._defer_obstacles()
        return self._read()

    # --- world -------------------------------------------------------------------------------------------------
    def _box(self, half, pos, mass=0.0, rgba=(0.7, 0.7, 0.7, 1), friction=None, orn=(0, 0, 0, 1)):
        c, p = self._client, self._p
        col = c.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        body = c.createMultiBody(baseMass=mass, baseCollisionShapeIndex=col, basePosition=pos, baseOrientation=orn)
        c.changeVisualShape(body, -1, rgbaColor=rgba)
        if friction is not None:
            c.changeDynamics(body, -1, lateralFriction=friction, restitution=self.profile.contact.restitution)
        return body

    def _build_static(self) -> None:
        fr = self.profile.contact.table_friction
        self.table = self._box([2.0, 0.6, 0.05], [0.3, 0, -0.05], friction=fr, rgba=(0.55, 0.45, 0.35, 1))
        self.buckets: dict[int, str] = {}
        self.bar = -1
        self._landing_names = {self.table: "table"}
        if not self.settings.obstacles:
            return
        self._build_obstacles()

    def _build_obstacles(self) -> None:
        cell = self.profile.cell
        fr = self.profile.contact.table_friction
        bar = cell.bar
        # the bar as a barrier from the table up to its top: a flight that would pass under a high-jump bar has
        # failed just as one that hits it, and this way the plant says so by contact
        self.bar = self._box([bar.thickness / 2, 0.5, bar.height / 2], [bar.x, 0, bar.height / 2],
                             friction=fr, rgba=(0.8, 0.1, 0.1, 1))
        for b in cell.buckets:
            r = b.opening_diameter / 2
            wall_t = 0.004
            n = 16
            seg = 2 * (r + wall_t) * math.tan(math.pi / n) + 0.002
            for k in range(n):
                ang = 2 * math.pi * k / n
                pos = [b.range + (r + wall_t / 2) * math.cos(ang), (r + wall_t / 2) * math.sin(ang), b.rim_height / 2]
                orn = self._p.getQuaternionFromEuler([0, 0, ang])
                body = self._box([wall_t / 2, seg / 2, b.rim_height / 2], pos, friction=fr, orn=orn,
                                 rgba=(0.2, 0.3, 0.8, 1))
                self.buckets[body] = b.name
            floor = self._box([r, r, 0.001], [b.range, 0, 0.001], friction=fr, rgba=(0.2, 0.3, 0.8, 1))
            self.buckets[floor] = b.name
        self._landing_names = {self.table: "table", self.bar: "bar", **self.buckets}

    def _build_finger(self, setup: ThrowSetup) -> None:
        c, p = self._client, self._p
        f = self.profile.finger
        g = f.geometry
        contact = self.profile.contact
        # link frames: x along the link at zero joint angle; joints rotate about -y (positive lifts +x to +z)
        prox_col = c.createCollisionShape(p.GEOM_BOX, halfExtents=[g.proximal / 2, 0.004, 0.004])
        # fingertip shapes in the distal link frame (origin at the elbow, x along the distal link)
        blade_dir = g.blade_angle
        ux = np.array([math.cos(blade_dir), math.sin(blade_dir)])  # blade direction, in (x, z) of the distal frame
        nz = np.array([-ux[1], ux[0]])  # blade normal (toward the wall side)
        corner = np.array([g.distal, 0.0])
        t = g.blade_thickness
        sponge = f.sensor.sponge_thickness
        wall_t = 0.002
        wall_c = corner - ux * wall_t / 2 + nz * (g.wall_height / 2 - t / 2)
        sponge_c = corner + ux * sponge / 2 + nz * (g.wall_height / 2)
        distal_bar_len = g.distal
        shapes = [
            ([wall_t / 2, g.width / 2, g.wall_height / 2], wall_c, blade_dir),
            ([sponge / 2, g.width / 2 * 0.9, g.wall_height / 2], sponge_c, blade_dir),
            ([distal_bar_len / 2, 0.004, 0.004], np.array([distal_bar_len / 2, 0.0]) + nz * g.wall_height, 0.0),
        ]
        self._blade_frame = (corner, ux, nz)
        dist_col = c.createCollisionShapeArray(
            shapeTypes=[p.GEOM_BOX] * len(shapes),
            halfExtents=[s[0] for s in shapes],
            collisionFramePositions=[[s[1][0], 0.0, s[1][1]] for s in shapes],
            collisionFrameOrientations=[p.getQuaternionFromEuler([0, -s[2], 0]) for s in shapes],
        )
        # the blade: flat on top (the scooping surface, at the angle of attack) and bevelled underneath to a thin
        # leading edge, like a spatula; a convex hull. Its kinematic edge E is the edge's underside at (L, 0).
        L, t_edge = g.blade_length, 0.0003
        bevel = min(0.6 * L, (t - t_edge) / math.tan(math.radians(12.0)))
        outline = [(0.0, -t), (L - bevel, -t), (L, -t_edge), (L, 0.0), (0.0, 0.0)]
        verts = []
        for (u, n) in outline:
            pt = corner + ux * u + nz * n
            for yy in (-g.width / 2, g.width / 2):
                verts.append([float(pt[0]), yy, float(pt[1])])
        blade_col = c.createCollisionShape(p.GEOM_MESH, vertices=verts)
        blade_mid = corner + ux * L / 2 - nz * t / 2
        self._blade_mid = (float(blade_mid[0]), float(blade_mid[1]))
        carriage_col = c.createCollisionShape(p.GEOM_SPHERE, radius=0.001)
        th1, th2 = setup.start_motor_pos
        self.body = c.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=-1,
            basePosition=[0, 0, setup.tcp_height],
            linkMasses=[self.settings.arm_mass, g.link_mass, g.distal_mass * 0.8],
            linkCollisionShapeIndices=[carriage_col, prox_col, dist_col],
            linkVisualShapeIndices=[-1, -1, -1],
            linkPositions=[[0, 0, 0], [0, 0, 0], [g.proximal, 0, 0]],
            linkOrientations=[[0, 0, 0, 1]] * 3,
            linkInertialFramePositions=[[0, 0, 0], [g.proximal / 2, 0, 0], [g.distal * 0.7, 0, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 3,
            linkParentIndices=[0, 1, 2],
            linkJointTypes=[p.JOINT_PRISMATIC, p.JOINT_REVOLUTE, p.JOINT_REVOLUTE],
            linkJointAxis=[[1, 0, 0], [0, -1, 0], [0, -1, 0]],
        )
        # rotor inertia folded into the links (about y); link inertia of thin bars about their COM
        J = f.rotor_inertia
        i_prox = g.link_mass * g.proximal**2 / 12 + J
        i_dist = g.distal_mass * 0.8 * g.distal**2 / 12 + J
        i_blade = g.distal_mass * 0.2 * g.blade_length**2 / 12
        c.changeDynamics(self.body, 1, localInertiaDiagonal=[1e-6, i_prox, 1e-6])
        c.changeDynamics(self.body, 2, localInertiaDiagonal=[1e-6, i_dist, 1e-6])
        for link in (0, 1, 2):
            c.changeDynamics(self.body, link, linearDamping=0, angularDamping=0, jointDamping=0,
                             restitution=contact.restitution)
        for link in (1, 2):
            c.changeDynamics(self.body, link, lateralFriction=contact.finger_friction)
        # the carriage must not collide with anything; the proximal link neither (it sits above the table)
        self._filter_finger([self.table, *([self.bar] if self.bar >= 0 else []), *self.buckets])
        # disable default motors
        c.setJointMotorControlArray(self.body, [1, 2], p.VELOCITY_CONTROL, forces=[0, 0])
        # joint states: carriage at tcp_x0, finger at the start angles
        c.resetJointState(self.body, 0, setup.tcp_x0, setup.tcp_v0)
        c.resetJointState(self.body, 1, th1, 0.0)
        c.resetJointState(self.body, 2, th2 - th1, 0.0)
        # the blade is its own body held to the distal link by a fixed constraint: a base's collision margin can
        # be set (a link's cannot in pybullet 3.2.7), which keeps its leading edge thin
        ls = c.getLinkState(self.body, 2, computeForwardKinematics=True)
        self.blade = c.createMultiBody(baseMass=g.distal_mass * 0.2, baseCollisionShapeIndex=blade_col,
                                       basePosition=ls[4], baseOrientation=ls[5],
                                       baseInertialFramePosition=[float(blade_mid[0]), 0, float(blade_mid[1])])
        c.changeDynamics(self.blade, -1, collisionMargin=self.settings.blade_margin, linearDamping=0,
                         angularDamping=0, lateralFriction=contact.finger_friction, restitution=contact.restitution,
                         localInertiaDiagonal=[1e-6, i_blade, 1e-6])
        # constraint frames are given relative to each body's centre of mass
        self._blade_cid = c.createConstraint(self.body, 2, self.blade, -1, p.JOINT_FIXED, [0, 0, 0],
                                             [-g.distal * 0.7, 0, 0], [-float(blade_mid[0]), 0, -float(blade_mid[1])])
        c.changeConstraint(self._blade_cid, maxForce=1e4)
        for link in (-1, 0, 1, 2):
            c.setCollisionFilterPair(self.body, self.blade, link, -1, 0)
        self.finger_bodies = {self.body, self.blade}
        self._check_pd_stability()
        if setup.extras.get("finger_on_table", True):
            self._place_finger_on_table(setup)
        else:  # held in the air (finger-only tests such as the PD step response)
            self._snap_blade()
            self.tcp_height = setup.tcp_height

    def _filter_finger(self, others) -> None:
        c = self._client
        for other in others:
            c.setCollisionFilterPair(self.body, other, 0, -1, 0)
            c.setCollisionFilterPair(self.body, other, 1, -1, 0)

    def _check_pd_stability(self) -> None:
        """The PD runs explicitly at the physics rate: its damping term is stable only while Kd·dt/I < 2 for the
        smallest inertia the motors see (and free of sign-alternating chatter below 1). Refuse a finger that would
        chatter rather than report flicks from a limit cycle."""
        c = self._client
        q = [s[0] for s in c.getJointStates(self.body, [0, 1, 2])]
        m = np.array(c.calculateMassMatrix(self.body, q))[1:, 1:]
        t_inv = np.array([[1.0, 0.0], [-1.0, 1.0]])  # joint coords (θ1, θ2 − θ1) from motor angles (θ1, θ2)
        lam = float(np.linalg.eigvalsh(t_inv.T @ m @ t_inv).min())
        ratio = self.profile.finger.gains.d * self.settings.physics_dt / lam
        if ratio >= 1.0:
            raise BackendError(
                f"the finger's PD would chatter: D·dt/I = {ratio:.2f} >= 1 (D {self.profile.finger.gains.d} N·m·s/rad, "
                f"dt {self.settings.physics_dt:.2e} s, smallest motor-side inertia {lam:.2e} kg·m²); raise "
                "finger.rotor_inertia or use a smaller physics step", field="finger.rotor_inertia")

    def _snap_blade(self) -> None:
        """Put the blade body exactly where its fixed constraint holds it (its COM in the distal link's frame)."""
        c = self._client
        ls = c.getLinkState(self.body, 2, computeForwardKinematics=True)
        m = np.array(c.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        com = np.array(ls[4]) + m @ np.array([self._blade_mid[0], 0.0, self._blade_mid[1]])
        c.resetBasePositionAndOrientation(self.blade, com.tolist(), ls[5])
        c.resetBaseVelocity(self.blade, [0, 0, 0], [0, 0, 0])

    def _place_finger_on_table(self, setup: ThrowSetup) -> None:
        """Set the TCP height so the blade touches the table with an exact zero gap (no initial overlap)."""
        c = self._client
        z = setup.tcp_height
        for _ in range(20):
            c.resetBasePositionAndOrientation(self.body, [0, 0, z], [0, 0, 0, 1])
            self._snap_blade()
            pts = c.getClosestPoints(self.blade, self.table, 0.05)
            if not pts:
                z -= 0.01
                continue
            d = min(pt[8] for pt in pts)
            if abs(d) < 1e-7:
                break
            z -= d
        self.tcp_height = z

    def _object_hull(self, o: ObjectSpec) -> list[list[float]]:
        t = o.thickness
        ch = o.chamfer
        verts = []
        if o.shape == "disc":
            assert o.diameter is not None  # the profile's shape validator: a disc has a diameter
            r = o.diameter / 2
            n = 32
            for k in range(n):
                a = 2 * math.pi * k / n
                ca, sa = math.cos(a), math.sin(a)
                for (rr, zz) in ((r - ch, -t / 2), (r, -t / 2 + ch), (r, t / 2 - ch), (r - ch, t / 2)):
                    verts.append([rr * ca, rr * sa, zz])
        else:
            assert o.length is not None and o.width is not None  # ... and a box its length and width
            hl, hw = o.length / 2, o.width / 2
            for sx in (-1, 1):
                for sy in (-1, 1):
                    for (dx, zz) in ((ch, -t / 2), (0.0, -t / 2 + ch), (0.0, t / 2 - ch), (ch, t / 2)):
                        verts.append([sx * (hl - dx), sy * (hw - dx), zz])
        return verts

    def _build_object(self, setup: ThrowSetup) -> None:
        c, p = self._client, self._p
        o = self.obj_spec
        ns = self.ns
        col = c.createCollisionShape(p.GEOM_MESH, vertices=self._object_hull(o))
        yaw = ns.object_yaw
        orn = p.getQuaternionFromEuler([0, 0, yaw])
        x0 = setup.object_x0 + ns.object_dx
        if setup.extras.get("object_absent", False):  # a tare: the object lies far behind the finger's reach
            x0 = setup.object_x0 - 1.0
        com = [o.com_offset[0], o.com_offset[1], 0.0]
        if o.shape == "disc" and ns.object_spin:  # a disc is put down turned any way about its axis
            cs, sn = math.cos(ns.object_spin), math.sin(ns.object_spin)
            com = [cs * com[0] - sn * com[1], sn * com[0] + cs * com[1], 0.0]
        self.obj = c.createMultiBody(baseMass=o.mass * ns.mass_scale, baseCollisionShapeIndex=col,
                                     basePosition=[x0, ns.object_dy, o.thickness / 2 + 0.002],
                                     baseOrientation=orn, baseInertialFramePosition=com)
        c.changeDynamics(self.obj, -1, collisionMargin=self.settings.object_margin, linearDamping=0,
                         angularDamping=0, lateralFriction=1.0, restitution=self.profile.contact.restitution)
        # friction of a pair is the product of the two bodies' coefficients: object 1.0 x table/finger values
        contact = self.profile.contact
        c.changeDynamics(self.table, -1, lateralFriction=contact.table_friction * ns.table_friction_scale)
        for body, link in ((self.body, 1), (self.body, 2), (self.blade, -1)):
            c.changeDynamics(body, link, lateralFriction=contact.finger_friction * ns.finger_friction_scale)
        if setup.extras.get("placed", False):
            self._place_on_finger()
            return
        # drop onto the table with an exact zero gap
        for _ in range(20):
            pos, q = c.getBasePositionAndOrientation(self.obj)
            pts = c.getClosestPoints(self.obj, self.table, 0.05)
            d = min(pt[8] for pt in pts)
            if abs(d) < 1e-7:
                break
            c.resetBasePositionAndOrientation(self.obj, [pos[0], pos[1], pos[2] - d], q)

    def _place_on_finger(self) -> None:
        """The paper's calibration flicks (Sec. III-A): the object put on the finger at (α_s, δ_s), against the wall.

        It is laid on the blade's top face with its rear edge on the sponge's face. A 70 mm object on the 70 mm blade
        reaches past the blade's edge, and the blade meets the table there, so it is tilted about its rear edge until
        its front just touches the table: zero gap to the blade, the sponge and the table, no overlap anywhere. The
        controller then holds the finger still until it is at rest. Placement noise keeps the yaw and y spread (an
        operator puts it down in any orientation) but not the x shift: it is pushed against the wall."""
        c = self._client
        o = self.obj_spec
        corner, ux, nz = self._blade_frame
        ls = c.getLinkState(self.body, 2, computeForwardKinematics=True)
        rot = np.array(c.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        to_world = lambda v2: rot @ np.array([v2[0], 0.0, v2[1]])  # noqa: E731  distal-frame (x, z) vector
        u_w, n_w = to_world(ux), to_world(nz)
        u_w, n_w = u_w / np.linalg.norm(u_w), n_w / np.linalg.norm(n_w)
        half_len = o.footprint_length / 2
        sponge = self.profile.finger.sensor.sponge_thickness
        pivot = np.array(ls[4]) + to_world(corner + ux * sponge)
        pivot[1] += self.ns.object_dy
        cy, sy = math.cos(self.ns.object_yaw), math.sin(self.ns.object_yaw)

        def gap(body, link=-1):
            pts = c.getClosestPoints(self.obj, body, 0.05, linkIndexA=-1, linkIndexB=link)
            return min((pt[8] for pt in pts), default=0.05)

        def pose(phi):
            ex = math.cos(phi) * u_w + math.sin(phi) * n_w  # the object's x axis, toward the blade's edge
            ez = -math.sin(phi) * u_w + math.cos(phi) * n_w
            ey = np.cross(ez, ex)
            orn = self._quat_from_matrix(np.column_stack([cy * ex + sy * ey, -sy * ex + cy * ey, ez]))
            pos = pivot + ex * half_len + ez * (o.thickness / 2)
            for _ in range(30):  # zero gap to the blade (along its normal) and to the sponge (along the blade)
                c.resetBasePositionAndOrientation(self.obj, pos.tolist(), orn)
                d_blade, d_wall = gap(self.blade), gap(self.body, 2)
                if abs(d_blade) < 1e-7 and abs(d_wall) < 1e-7:
                    break
                pos = pos - n_w * d_blade - u_w * d_wall
            c.resetBasePositionAndOrientation(self.obj, pos.tolist(), orn)
            return gap(self.table)

        lo, hi = 0.0, math.radians(45.0)
        if pose(lo) < 0.0:  # it reaches into the table: tilt it up about its rear edge until it just touches
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if pose(mid) < 0.0:
                    lo = mid
                else:
                    hi = mid
            pose(hi)
        c.resetBaseVelocity(self.obj, [0, 0, 0], [0, 0, 0])

    @staticmethod
    def _quat_from_matrix(m: np.ndarray) -> list[float]:
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = 2.0 * math.sqrt(tr + 1.0)
            return [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
        q[3] = (m[k, j] - m[j, k]) / s
        return q

    # --- stepping ----------------------------------------------------------------------------------------------
    def _send_internal(self, command: Command) -> Command:
        """The command (clipped by ``Backend.send``) drives the coming period's PD loop and arm ramp."""
        self._cmd = command
        return command

    def _clip_time(self) -> float:
        return self.t

    def simulation(self) -> BulletPlant:
        return self

    def fidelity(self) -> str:
        return self.settings.fidelity

    def _bind_hot_calls(self) -> None:
        """Resolve the per-step client calls once (BulletClient looks each attribute up on every use)."""
        c = self._client
        self._getJointStates = c.getJointStates
        self._setJointMotorControlArray = c.setJointMotorControlArray
        self._stepSimulation = c.stepSimulation
        self._getBaseVelocity = c.getBaseVelocity
        self._getBasePositionAndOrientation = c.getBasePositionAndOrientation
        self._getContactPoints = c.getContactPoints
        self._applyExternalForce = c.applyExternalForce
        self._getMatrixFromQuaternion = c.getMatrixFromQuaternion

    def _motor_state(self):
        js = self._getJointStates(self.body, [0, 1, 2])
        x, xd = js[0][0], js[0][1]
        q1, q1d = js[1][0], js[1][1]
        q2, q2d = js[2][0], js[2][1]
        return x, xd, (q1, q1 + q2), (q1d, q1d + q2d)

    def _physics_step(self) -> None:
        cmd = self._cmd
        tl = self.profile.finger.torque_limit
        _, _, th, thd = self._motor_state()
        tau = []
        for i in range(2):
            u = cmd.kp * (cmd.setpoint[i] - th[i]) - cmd.kd * thd[i] + self._torque_noise[i]
            tau.append(min(max(u, -tl), tl))
        self._last_torque = (tau[0], tau[1])
        self._torque_sum[0] += tau[0]
        self._torque_sum[1] += tau[1]
        self._setJointMotorControlArray(self.body, [1, 2], self._p.TORQUE_CONTROL, forces=[tau[0] + tau[1], tau[1]])
        if self.settings.drag:
            self._apply_drag()
        self._stepSimulation()
        self.t += self.settings.physics_dt

    def _apply_drag(self) -> None:
        o = self.obj_spec
        v, _ = self._getBaseVelocity(self.obj)
        sp = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if sp < 1e-3:
            return
        pos, q = self._getBasePositionAndOrientation(self.obj)
        m = self._getMatrixFromQuaternion(q)
        n = (m[2], m[5], m[8])  # body z axis (face normal) in world
        cos_n = abs(n[0] * v[0] + n[1] * v[1] + n[2] * v[2]) / sp
        sin_n = math.sqrt(max(0.0, 1.0 - cos_n * cos_n))
        area = cos_n * o.face_area + sin_n * o.footprint_length * o.thickness
        k = 0.5 * AIR_DENSITY * o.drag_coefficient * area * sp
        self._applyExternalForce(self.obj, -1, [-k * v[0], -k * v[1], -k * v[2]], pos, self._p.WORLD_FRAME)

    def _update_arm(self) -> None:
        a_max = self.profile.arm.max_acceleration
        target = self._cmd.arm_velocity * self.ns.arm_speed_scale
        dv = target - self._arm_v_cmd
        step = a_max * CONTROL_PERIOD
        self._arm_v_cmd += min(max(dv, -step), step)
        self._client.setJointMotorControl2(self.body, 0, self._p.VELOCITY_CONTROL, targetVelocity=self._arm_v_cmd,
                                           force=self.settings.arm_force)

    def step(self) -> CellState:
        if self.settings.multirate:
            return self._step_multirate()
        self._update_arm()
        self._torque_noise = self._rng.normal(0.0, self.ns.torque_noise_std, 2) if self.ns.torque_noise_std else (0, 0)
        self._torque_sum = [0.0, 0.0]
        for _ in range(self._substeps):
            self._physics_step()
            self._observe()
        # the torque reading is the driver's estimate over the control period (its current is measured and filtered
        # at a far higher rate than 500 Hz), not the last physics step's value: a sub-millisecond contact spike shows
        # in the average, where a point sample would catch it only by chance
        self._last_torque = (self._torque_sum[0] / self._substeps, self._torque_sum[1] / self._substeps)
        return self._read()

    def _observe(self, sample: bool = True) -> None:
        """Release and landing from the object's contacts after a physics step; a path sample when ``sample`` (the
        reference samples every physics step, the fast plant once per control period, so that the path's fit
        weighs its whole flight evenly whatever the step) and at the landing."""
        f = self.flight
        points = self._getContactPoints(self.obj)
        contacts = {pt[2] for pt in points}
        self._contacts = contacts
        pos, _ = self._getBasePositionAndOrientation(self.obj)
        if contacts & self.finger_bodies:
            # still (or again) on the finger: whatever happened since the last contact was not the flight
            f.last_finger_contact_t = self.t
            f.release_t = None
            f.landing_t = f.landing_body = f.landing_pos = None
            f.samples.clear()
            f.max_z = -math.inf
            return
        if f.landing_t is not None:
            return
        if f.last_finger_contact_t is None:
            return  # never touched the finger yet
        if f.release_t is None:
            f.release_t = f.last_finger_contact_t
        # landing: first contact with table, bar or a bucket after release. pybullet also reports speculative
        # points, up to its contact-breaking threshold *apart* (positive distance, no force): an object passing
        # 1 mm above the bar's edge is not touching it. A point lands the object only if the bodies touch
        # (signed distance <= 0) or push on each other (normal force > 0).
        landing = None
        for pt in points:
            name = self._landing_names.get(pt[2])
            if name is not None and (pt[8] <= 0.0 or pt[9] > 0.0):
                landing = name
                break
        if sample or landing is not None:
            f.samples.append((self.t, pos[0], pos[1], pos[2]))
            f.max_z = max(f.max_z, pos[2])
        if landing is not None:
            f.landing_t = self.t
            f.landing_body = landing
            f.landing_pos = pos

    # --- multi-rate stepping (the fast fidelity, issue 18) ---------------------------------------------------------
    def _step_multirate(self) -> CellState:
        """One control period of the fast plant. With the finger in the simulation: the reference's substeps, with
        the solver cut to ``quasi_static_iterations`` while the carry is quasi-static; then, once the object has
        left the finger for good, the finger and the arm leave the simulation."""
        if self._detached is not None:
            return self._step_alone()
        s = self.settings
        self._update_arm()
        self._torque_noise = self._rng.normal(0.0, self.ns.torque_noise_std, 2) if self.ns.torque_noise_std else (0, 0)
        self._torque_sum = [0.0, 0.0]
        iterations = s.quasi_static_iterations if s.quasi_static_iterations and self._quasi_static() \
            else s.solver_iterations
        if iterations != self._iterations:
            self._client.setPhysicsEngineParameter(numSolverIterations=iterations)
            self._iterations = iterations
        self.periods["full" if iterations == s.solver_iterations else "quasi_static"] += 1
        last = self._substeps - 1
        for k in range(self._substeps):
            self._physics_step()
            self._observe(sample=k == last)
        self._last_torque = (self._torque_sum[0] / self._substeps, self._torque_sum[1] / self._substeps)
        if self._obstacles_out is not None and (self.flight.release_t is not None or self._near_deferred()):
            self._restore_obstacles()
        state = self._read()
        if s.detach_after > 0.0 and self._left_for_good():
            self._detach(state)
        return state

    #: the carry is quasi-static after the command has held this many control periods (20 ms: the PD's transient
    #: after a setpoint or gain change, P 12-48 N·m/rad with D 0.6 on ~1e-3 kg·m², has decayed well within it)
    STEADY_PERIODS = 10
    #: ... and while the object moves with the blade within these (m/s, rad/s): at rest on it, not sliding
    REST_SPEED = 0.005
    REST_SPIN = 0.2
    #: ... and the finger's joints turn slower than this (rad/s): it holds its setpoint
    HOLD_RATE = 0.2

    def _quasi_static(self) -> bool:
        """The object at rest on the finger, off the table, under a command that has not changed for
        ``STEADY_PERIODS``: the carry before the flick. Decided at the start of a control period from the state
        the last one left; any sliding, turning or new command brings the full solver back at once."""
        cmd = self._cmd
        key = (cmd.setpoint, cmd.kp, cmd.kd)
        prev, n = self._steady
        n = n + 1 if key == prev else 0
        self._steady = (key, n)
        contacts = self._contacts
        if n < self.STEADY_PERIODS or not contacts & self.finger_bodies or any(
                b in self._landing_names and b != self.table for b in contacts):
            return False
        js = self._getJointStates(self.body, [1, 2])
        if abs(js[0][1]) > self.HOLD_RATE or abs(js[1][1]) > self.HOLD_RATE:
            return False
        vo, wo = self._getBaseVelocity(self.obj)
        vb, wb = self._getBaseVelocity(self.blade)
        dv = math.sqrt(sum((a - b) ** 2 for a, b in zip(vo, vb, strict=True)))
        dw = math.sqrt(sum((a - b) ** 2 for a, b in zip(wo, wb, strict=True)))
        return dv < self.REST_SPEED and dw < self.REST_SPIN

    #: the deferred obstacles come back once the object is within this of one (m); the finger's parts stay within
    #: ~0.15 m of the fingertip, which stops at the flick point, 0.6 m before the bar (profiles/lab.yaml)
    OBSTACLE_REACH = 0.10

    def _obstacle_aabbs(self) -> dict[str, list[float]]:
        """Each obstacle as one box (the union of its bodies' AABBs): the table's, the bar's and each bucket's."""
        c = self._client
        boxes: dict[str, list[float]] = {}
        for body, name in self._landing_names.items():
            lo, hi = c.getAABB(body)
            b = boxes.setdefault(name, [*lo, *hi])
            boxes[name] = [min(b[0], lo[0]), min(b[1], lo[1]), min(b[2], lo[2]),
                           max(b[3], hi[0]), max(b[4], hi[1]), max(b[5], hi[2])]
        return boxes

    def _defer_obstacles(self) -> None:
        """Take the bar and the buckets out of the world (the fast plant, before the object leaves the finger)."""
        c = self._client
        self._obstacles_out = [box for name, box in self._obstacle_aabbs().items() if name != "table"]
        for body in [self.bar, *self.buckets]:
            c.removeBody(body)
        self.bar = -1
        self.buckets = {}
        self._landing_names = {self.table: "table"}

    def _near_deferred(self) -> bool:
        pos, _ = self._getBasePositionAndOrientation(self.obj)
        v, _ = self._getBaseVelocity(self.obj)
        reach = self.OBSTACLE_REACH + 2.0 * CONTROL_PERIOD * math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        assert self._obstacles_out is not None
        return _within(self._obstacles_out, pos, reach)

    def _restore_obstacles(self) -> None:
        """Put the bar and the buckets back (the same bodies as the reference builds, under new body ids)."""
        self._build_obstacles()
        if self._detached is None:
            self._filter_finger([self.bar, *self.buckets])
        self._obstacles_out = None

    #: the object counts as gone when no part of it is within this of the finger (m)
    CLEAR_OF_FINGER = 0.01

    def _left_for_good(self) -> bool:
        """Released, not landed, no contact with anything for ``detach_after``, at least ``CLEAR_OF_FINGER`` from
        every part of the finger and moving away from the blade."""
        f = self.flight
        if f.release_t is None or f.landing_t is not None or f.last_finger_contact_t is None or self._contacts:
            return False
        if self.t - f.last_finger_contact_t < self.settings.detach_after - 1e-9:
            return False
        c = self._client
        for body in (self.blade, self.body):
            if c.getClosestPoints(self.obj, body, self.CLEAR_OF_FINGER):
                return False
        po, _ = self._getBasePositionAndOrientation(self.obj)
        pb, _ = self._getBasePositionAndOrientation(self.blade)
        vo, _ = self._getBaseVelocity(self.obj)
        vb, _ = self._getBaseVelocity(self.blade)
        return sum((a - b) * (u - w) for a, b, u, w in zip(po, pb, vo, vb, strict=True)) > 0.0

    def _detach(self, state: CellState) -> None:
        """The finger and the arm leave the simulation: the object flies alone with the table, the bar and the
        buckets. The arm's carriage is velocity-controlled with ``arm_force`` (2000 N on ~5 kg: it reaches a
        command that ramps by at most a_max·T = 8 mm/s a period within one physics step), so from here on its speed
        is the ramped command and its position the integral; the finger's reading is frozen where it was (no
        contact can reach it any more, and nothing downstream uses it after release)."""
        c = self._client
        c.removeConstraint(self._blade_cid)
        c.removeBody(self.blade)
        c.removeBody(self.body)
        self.finger_bodies = set()
        self._detached = {"x": state.tcp_x, "v": state.tcp_v, "th": state.motor_pos}
        self._last_torque = (0.0, 0.0)
        self._fine = True
        # the obstacles as boxes: the table's top, the bar, each bucket as one box round its walls and floor
        self._obstacle_boxes = list(self._obstacle_aabbs().values())
        com = np.array([*self.obj_spec.com_offset[:2], 0.0])
        self._obj_radius = float(max(np.linalg.norm(np.array(v) - com) for v in self._object_hull(self.obj_spec)))
        self._obj_mass = float(c.getDynamicsInfo(self.obj, -1)[0])
        self._v_fine = tuple(self._getBaseVelocity(self.obj)[0])

    def _near_obstacle(self) -> bool:
        """Whether the object could touch an obstacle within the next two control periods (its bounding sphere
        against each obstacle's box, with ``landing_margin`` to spare)."""
        pos, _ = self._getBasePositionAndOrientation(self.obj)
        v, _ = self._getBaseVelocity(self.obj)
        reach = self._obj_radius + self.settings.landing_margin + 2.0 * CONTROL_PERIOD * math.sqrt(
            v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        return _within(self._obstacle_boxes, pos, reach)

    def _step_alone(self) -> CellState:
        """A control period of the object alone: one step of a control period while it is clear of every obstacle,
        the reference's fine steps near one (the landing).

        A coarse step lands the object where the reference's fine steps would have put it: the fine steps'
        translation (semi-implicit Euler at ``physics_dt`` under gravity and the drag, the drag from each fine
        step's own velocity and face orientation, exactly as ``_apply_drag`` computes it) is integrated here, and
        the one coarse step is given the force that takes it to the same place (``_coarse_flight``). The rotation
        is pybullet's own (no torque acts on the object alone). Only the drag's orientation within the period is
        approximated (the face normal turned at the period's angular velocity)."""
        c, s, d = self._client, self.settings, self._detached
        assert d is not None
        # the arm, as its velocity-controlled carriage follows the ramped command (see _detach)
        a_step = self.profile.arm.max_acceleration * CONTROL_PERIOD
        target = self._cmd.arm_velocity * self.ns.arm_speed_scale
        self._arm_v_cmd += min(max(target - self._arm_v_cmd, -a_step), a_step)
        d["v"] = self._arm_v_cmd
        d["x"] += d["v"] * CONTROL_PERIOD
        fine = self._near_obstacle()
        if fine != self._fine:
            if fine:  # back to the fine steps: the body takes the fine path's velocity
                _, w = self._getBaseVelocity(self.obj)
                c.resetBaseVelocity(self.obj, list(self._v_fine), w)
            else:  # the fine path's velocity, carried by _coarse_flight from here on
                self._v_fine = tuple(self._getBaseVelocity(self.obj)[0])
            c.setPhysicsEngineParameter(fixedTimeStep=s.physics_dt if fine else self._substeps * s.physics_dt)
            self._fine = fine
        self.periods["alone_fine" if fine else "alone_coarse"] += 1
        if fine:
            last = self._substeps - 1
            for k in range(self._substeps):
                if s.drag:
                    self._apply_drag()
                self._stepSimulation()
                self.t += s.physics_dt
                self._observe(sample=k == last)
        else:
            self._coarse_flight()
            self._stepSimulation()
            for _ in range(self._substeps):  # the same clock as the fine steps, to the last bit
                self.t += s.physics_dt
            self._observe()
        return self._read()

    def _coarse_flight(self) -> None:
        """Integrate the fine steps' translation over one control period and apply the force that makes the one
        coarse step (semi-implicit Euler too: v' = v + H·(g + F/m), x' = x + H·v') end at the same position.

        The body's own velocity then differs from the fine path's by about a·(H − h)/2 (the semi-implicit offset of
        a step H against a step h under an acceleration a); the fine path's velocity is kept in ``_v_fine`` and
        given back to the body when the fine steps resume."""
        s, o = self.settings, self.obj_spec
        h = s.physics_dt
        n_sub = self._substeps
        big_h = n_sub * h
        pos, q = self._getBasePositionAndOrientation(self.obj)
        u, w = self._getBaseVelocity(self.obj)
        m = self._obj_mass
        vx, vy, vz = self._v_fine
        x0 = (pos[0], pos[1], pos[2])
        x, y, z = x0
        if s.drag:
            r = self._getMatrixFromQuaternion(q)
            nx, ny, nz = r[2], r[5], r[8]  # body z axis (face normal) in world
            wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            if wn > 0.0:  # the normal turns by |w|·h about w each fine step (Rodrigues)
                kx, ky, kz = w[0] / wn, w[1] / wn, w[2] / wn
                ca, sa = math.cos(wn * h), math.sin(wn * h)
        c_drag = 0.5 * AIR_DENSITY * o.drag_coefficient
        for _ in range(n_sub):
            ax = ay = 0.0
            if s.drag:
                sp = math.sqrt(vx * vx + vy * vy + vz * vz)
                if sp >= 1e-3:
                    cos_n = abs(nx * vx + ny * vy + nz * vz) / sp
                    sin_n = math.sqrt(max(0.0, 1.0 - cos_n * cos_n))
                    area = cos_n * o.face_area + sin_n * o.footprint_length * o.thickness
                    k = c_drag * area * sp
                    ax, ay, az_d = -k * vx / m, -k * vy / m, -k * vz / m
                else:
                    az_d = 0.0
                if wn > 0.0:
                    kn = kx * nx + ky * ny + kz * nz
                    cx, cy, cz = ky * nz - kz * ny, kz * nx - kx * nz, kx * ny - ky * nx
                    nx, ny, nz = (nx * ca + cx * sa + kx * kn * (1 - ca), ny * ca + cy * sa + ky * kn * (1 - ca),
                                  nz * ca + cz * sa + kz * kn * (1 - ca))
            else:
                az_d = 0.0
            vx, vy, vz = vx + h * ax, vy + h * ay, vz + h * (az_d - GRAVITY)
            x, y, z = x + h * vx, y + h * vy, z + h * vz
        self._v_fine = (vx, vy, vz)
        # the coarse step's end velocity that reaches (x, y, z), and the force that gives it
        ex, ey, ez = (x - x0[0]) / big_h, (y - x0[1]) / big_h, (z - x0[2]) / big_h
        f = [m * (ex - u[0]) / big_h, m * (ey - u[1]) / big_h, m * ((ez - u[2]) / big_h + GRAVITY)]
        self._applyExternalForce(self.obj, -1, f, pos, self._p.WORLD_FRAME)

    def _read(self) -> CellState:
        if self._detached is not None:
            d = self._detached
            return CellState(t=self.t, tcp_x=d["x"], tcp_v=d["v"], motor_pos=d["th"], motor_vel=(0.0, 0.0),
                             motor_torque=(0.0, 0.0), proximity=None)
        x, xd, th, thd = self._motor_state()
        prox = self._proximity()
        # sensor latency: a queue of readings
        lat = self.ns.sensor_latency_periods
        self._prox_queue.append(prox)
        if len(self._prox_queue) > lat:
            prox = self._prox_queue.pop(0)
        else:
            prox = None
        return CellState(
            t=self.t,
            tcp_x=x,
            tcp_v=xd,
            motor_pos=th,
            motor_vel=thd,
            motor_torque=self._last_torque,
            proximity=prox,
        )

    def _proximity(self) -> float | None:
        """Ray from the sensor in the wall, along the blade, through the sponge; distance if the object is in range."""
        c = self._client
        sensor = self.profile.finger.sensor
        corner, ux, nz = self._blade_frame
        # the sensor sits in the wall behind the sponge; the ray starts at the sponge's face (a ray that starts
        # inside the sponge would report the sponge), so distances are measured from the sensor itself
        face = sensor.sponge_thickness + 1e-4
        if face >= sensor.window_max:
            return None
        start_l = corner + nz * sensor.height + ux * face
        end_l = corner + nz * sensor.height + ux * sensor.window_max
        ls = c.getLinkState(self.body, 2, computeForwardKinematics=True)
        pos, orn = ls[4], ls[5]
        m = np.array(c.getMatrixFromQuaternion(orn)).reshape(3, 3)
        a = np.array(pos) + m @ np.array([start_l[0], 0.0, start_l[1]])
        b = np.array(pos) + m @ np.array([end_l[0], 0.0, end_l[1]])
        hit = c.rayTest(a.tolist(), b.tolist())[0]
        if hit[0] != self.obj:
            return None
        d = face + hit[2] * (sensor.window_max - face) + self.ns.sensor_noise(self._rng)
        if sensor.window_min <= d <= sensor.window_max:
            return d
        return None

    def object_in_flight(self) -> bool | None:
        f = self.flight
        return f.release_t is not None and f.landing_t is None

    def object_pose(self):
        return self._client.getBasePositionAndOrientation(self.obj)

    def safe_stop(self, reason: str) -> None:
        self._cmd = Command(0.0, self._cmd.setpoint, self._cmd.kp, self._cmd.kd)


def _within(boxes, pos, reach: float) -> bool:
    """Whether the point ``pos`` lies within ``reach`` of any axis-aligned box (x0, y0, z0, x1, y1, z1) of ``boxes``."""
    for b in boxes:
        dx = max(b[0] - pos[0], 0.0, pos[0] - b[3])
        dy = max(b[1] - pos[1], 0.0, pos[1] - b[4])
        dz = max(b[2] - pos[2], 0.0, pos[2] - b[5])
        if dx * dx + dy * dy + dz * dz <= reach * reach:
            return True
    return False
