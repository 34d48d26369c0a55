"""Where a throw starts: the :class:`~flickctl.domain.port.ThrowSetup` a backend arranges before a throw or a
placed calibration flick, from the profile's finger, arm and object (the controllers and the hardware pre-flight use
it)."""

from __future__ import annotations

from .kinematics import FiveBarKinematics
from .port import ThrowSetup
from .profile import Profile


def throw_setup(profile: Profile, object_name: str, alpha_i: float, seed: int = 0,
                approach_speed: float | None = None) -> tuple[ThrowSetup, float]:
    """Start of a throw: finger at (α_i, δ_i) with its edge on the table, the object ahead of it, the arm already at
    the approach speed (``approach_speed``, default the profile's ``arm.approach_speed``).

    Returns the setup and the object's far-edge x (for the scoop-failure window).
    """
    kin = FiveBarKinematics.from_finger(profile.finger)
    f = profile.finger
    o = profile.object(object_name)
    th = kin.motors_from_config(alpha_i, f.delta_i)
    edge_x, edge_z = kin.edge(*th)
    near = -profile.arm.object_offset
    obj_x = near + o.footprint_length / 2
    tip_x0 = near - profile.arm.start_gap
    setup = ThrowSetup(
        object_name=object_name,
        start_motor_pos=(float(th[0]), float(th[1])),
        tcp_height=-float(edge_z),
        tcp_x0=tip_x0 - float(edge_x),
        object_x0=obj_x,
        tcp_v0=profile.arm.approach_speed if approach_speed is None else approach_speed,
        seed=seed,
    )
    return setup, near + o.footprint_length


def placed_setup(profile: Profile, object_name: str, alpha_i: float, seed: int = 0) -> ThrowSetup:
    """Start of a placed flick: finger at (α_s, δ_s) with its edge on the table at the flick point, arm still, the
    object on the finger against the wall (the backend places it: ``extras["placed"]``)."""
    kin = FiveBarKinematics.from_finger(profile.finger)
    f = profile.finger
    a_s = kin.alpha_s(alpha_i, f.delta_i, f.delta_s)
    th = kin.motors_from_config(a_s, f.delta_s)
    edge_x, edge_z = kin.edge(*th)
    return ThrowSetup(object_name=object_name, start_motor_pos=(float(th[0]), float(th[1])),
                      tcp_height=-float(edge_z), tcp_x0=-float(edge_x), object_x0=0.0, tcp_v0=0.0, seed=seed,
                      extras={"placed": True})
