"""A landing is a touch, not a near miss: pybullet also reports speculative contact points, bodies up to its
contact-breaking threshold apart with no force between them. An object passing 1 mm above the bar's edge must not be
recorded as hitting it (found on the second cell: a point at +0.87 mm, normal force 0, was the first 'landing')."""

from __future__ import annotations

import math

import pybullet  # noqa: F401 - a core dependency: without it this module errors, it never skips

from flickctl.domain.profile import load_profile
from flickctl.services.controller import throw_setup
from flickctl.sim.plant import BulletPlant


def _point(body_b: int, distance: float, force: float) -> tuple:
    # getContactPoints' fields: 2 bodyUniqueIdB, 8 contactDistance, 9 normalForce
    pt = [0] * 14
    pt[2], pt[8], pt[9] = body_b, distance, force
    return tuple(pt)


def _released(plant: BulletPlant):
    """The plant with disc24 placed and the object marked as having left the finger; its flight record."""
    profile = plant.profile
    setup, _ = throw_setup(profile, "disc24", math.radians(30))
    plant.reset(setup)
    f = plant.flight
    f.last_finger_contact_t = f.release_t = plant.t
    return f


def test_a_speculative_point_near_the_bar_is_not_a_landing_and_a_touch_is():
    with BulletPlant(load_profile("profiles/lab.yaml").profile) as plant:
        f = _released(plant)
        plant._getContactPoints = lambda body: [_point(plant.bar, 0.001, 0.0)]
        plant._observe()
        assert f.landing_t is None and f.landing_body is None
        plant._getContactPoints = lambda body: [_point(plant.bar, 0.00015, 42.0)]  # inside the margins, pushing
        plant._observe()
        assert f.landing_body == "bar"


def test_a_penetrating_point_without_force_yet_is_a_landing():
    with BulletPlant(load_profile("profiles/lab.yaml").profile) as plant:
        f = _released(plant)
        plant._getContactPoints = lambda body: [_point(plant.table, -0.0002, 0.0)]
        plant._observe()
        assert f.landing_body == "table"
