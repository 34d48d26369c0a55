"""The simulated cell: the pybullet plant (an adapter of the backend port), its noise model and its camera."""

from __future__ import annotations


def open_backend(lp, *, noise=None, settings=None, hardware=None, emulate: bool = False, realtime: bool = False):
    """The ``sim`` entry of the backend registry (``flickctl.services.throwing.BACKENDS``): the pybullet plant of
    the profile's world. ``hardware``, ``emulate`` and ``realtime`` are the hardware backend's and unused here."""
    from .plant import BulletPlant

    return BulletPlant(lp.world, settings=settings, noise=noise)
