"""The pybullet plant: construction, zero-gap placement, the finger's PD step response, the IR sensor, determinism.

These are quick checks of the plant's pieces. The end-to-end scoop-and-flick credibility tests of the simulated-cell
issue are not here yet: the plant's scoop is not reliable (see simulation/README.md).
"""

from __future__ import annotations

import math

import pybullet  # noqa: F401 - a core dependency: without it this module errors, it never skips
import pytest

from flickctl.domain.kinematics import FiveBarKinematics
from flickctl.domain.port import Command, ThrowSetup
from flickctl.domain.profile import load_profile
from flickctl.services.controller import ThrowController, ThrowParams, throw_setup
from flickctl.sim.noise import NoiseModel
from flickctl.sim.plant import BulletPlant


@pytest.fixture(scope="module")
def profile():
    return load_profile("profiles/lab.yaml").profile


def test_connect_is_idempotent_and_context_managed(profile):
    plant = BulletPlant(profile)
    with plant:
        assert plant.connected
        plant.connect()
        assert plant.connected
    assert not plant.connected
    plant.disconnect()  # a second disconnect is harmless


def test_finger_and_object_start_with_zero_gap_to_the_table(profile):
    setup, _ = throw_setup(profile, "disc24", math.radians(30))
    with BulletPlant(profile) as plant:
        plant.reset(setup)
        c = plant._client
        blade_gap = min(pt[8] for pt in c.getClosestPoints(plant.blade, plant.table, 0.01))
        obj_gap = min(pt[8] for pt in c.getClosestPoints(plant.obj, plant.table, 0.01))
        assert abs(blade_gap) < 1e-6
        assert abs(obj_gap) < 1e-6
        # the zero-gap TCP height is within the blade's bevel and margin of the kinematic one
        assert abs(plant.tcp_height - setup.tcp_height) < 0.003
        # and nothing moves by itself: a still finger and object stay put for 0.1 s
        p0, _ = plant.object_pose()
        plant.send(Command(0.0, setup.start_motor_pos, profile.finger.gains.p_low, profile.finger.gains.d))
        for _ in range(50):
            s = plant.step()
        p1, _ = plant.object_pose()
        assert math.dist(p0, p1) < 2e-4
        assert max(abs(a - b) for a, b in zip(s.motor_pos, setup.start_motor_pos)) < math.radians(0.5)


def _step_response(profile, kp: float, alpha0: float, alpha1: float, delta: float, t_end: float = 0.4):
    kin = FiveBarKinematics.from_finger(profile.finger)
    start = tuple(float(x) for x in kin.motors_from_config(alpha0, delta))
    target = tuple(float(x) for x in kin.motors_from_config(alpha1, delta))
    setup = ThrowSetup("disc24", start, tcp_height=0.4, tcp_x0=-1.0, object_x0=0.0,
                       extras={"finger_on_table": False})
    alphas = []
    with BulletPlant(profile) as plant:
        plant.reset(setup)
        for _ in range(int(t_end / plant.period)):
            plant.send(Command(0.0, target, kp, profile.finger.gains.d))
            s = plant.step()
            alphas.append(float(kin.config_from_motors(*s.motor_pos)[0]))
    return alphas


@pytest.mark.parametrize("kp_name", ["p_low", "p_high"])
def test_pd_step_response_settles_without_overshoot(profile, kp_name):
    """A finger-only step (the flick's swing, in the air): the PD reaches the setpoint and does not overshoot."""
    g = profile.finger.gains
    kp = getattr(g, kp_name)
    a0, a1 = math.radians(36.0), math.radians(-5.0)
    alphas = _step_response(profile, kp, a0, a1, profile.finger.delta_f)
    overshoot = a1 - min(alphas)
    assert overshoot < math.radians(0.5), f"overshoot {math.degrees(overshoot):.2f} deg"
    assert abs(alphas[-1] - a1) < math.radians(0.5)
    # torque-limited: the swing takes longer than a few milliseconds, and is done within the window
    first_near = next(i for i, a in enumerate(alphas) if abs(a - a1) < math.radians(2.0))
    assert 5 < first_near < len(alphas) - 20


def test_proximity_sensor_reads_an_object_at_the_wall_and_nothing_when_empty(profile):
    setup, _ = throw_setup(profile, "disc24", math.radians(30))
    with BulletPlant(profile) as plant:
        s = plant.reset(setup)
        for _ in range(3):
            s = plant.step()
        assert s.proximity is None  # the object lies 3 cm ahead of the blade
        # put the object on the blade against the sponge: the sensor must see it inside its window
        c = plant._client
        ls = c.getLinkState(plant.body, 2, computeForwardKinematics=True)
        import numpy as np

        corner, ux, nz = plant._blade_frame
        m = np.array(c.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        o = profile.object("disc24")
        gap = profile.finger.sensor.sponge_thickness + 0.002 + o.diameter / 2
        centre_l = corner + ux * gap + nz * (o.thickness / 2 + 0.001)
        centre = np.array(ls[4]) + m @ np.array([centre_l[0], 0.0, centre_l[1]])
        c.resetBasePositionAndOrientation(plant.obj, centre.tolist(), ls[5])  # parallel to the blade
        d = plant._proximity()
        assert d is not None
        w = profile.finger.sensor
        assert w.window_min <= d <= w.window_max
        assert abs(d - (w.sponge_thickness + 0.002)) < 0.0015


def _trajectory(profile, seed: int, noise: NoiseModel, n: int = 150):
    params = ThrowParams(math.radians(30), 0.0, 0.5)
    setup, far = throw_setup(profile, "disc24", params.alpha_i, seed)
    out = []
    with BulletPlant(profile, noise=noise) as plant:
        s = plant.reset(setup)
        ctl = ThrowController(profile, params, setup, far)
        for _ in range(n):
            plant.send(ctl.update(s))
            s = plant.step()
            out.append((s.tcp_x, *s.motor_pos, *plant.object_pose()[0], ctl.state.value))
    return out


def test_same_seed_same_trajectory_and_seeds_differ(profile):
    noise = NoiseModel.default()
    a = _trajectory(profile, 11, noise)
    b = _trajectory(profile, 11, noise)
    c = _trajectory(profile, 12, noise)
    assert a == b  # bit-identical
    assert a != c


def test_noise_sample_is_seeded_and_none_is_nominal():
    m = NoiseModel.default()
    assert m.sample(3) == m.sample(3)
    assert m.sample(3) != m.sample(4)
    nominal = NoiseModel.none().sample(3)
    assert nominal.object_dx == 0.0 and nominal.mass_scale == 1.0 and nominal.torque_noise_std == 0.0
