"""The GIF recorder on a short real throw: frames are grabbed, saved, and show motion; the physics is untouched."""

from __future__ import annotations

import math

import numpy as np
import pybullet  # noqa: F401 - a core dependency: without it this module errors, it never skips
import pytest
from PIL import Image, ImageSequence

from flickctl.domain.profile import load_profile
from flickctl.errors import FlickctlError
from flickctl.services.controller import ThrowParams, run_throw
from flickctl.sim.plant import BulletPlant
from flickctl.sim.video import VideoRecorder

PARAMS = ThrowParams(math.radians(20), 0.0, 0.5)


@pytest.fixture(scope="module")
def profile():
    return load_profile("profiles/lab.yaml").profile


def _throw(profile, on_step=None):
    plant = BulletPlant(profile)
    try:
        ctl, _ = run_throw(plant, profile, "disc24", PARAMS, t_max=0.3, on_step=on_step)
        return [r.tcp_x for r in ctl.log.rows], plant.object_pose()
    finally:
        plant.disconnect()


def test_recorder_writes_an_animated_gif(profile, tmp_path):
    rec = VideoRecorder(every=10)
    with_rec = _throw(profile, rec)
    assert rec.frames > 5
    out = rec.save(tmp_path / "throw.gif")
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.n_frames > 5
        assert im.size == (960, 540)  # at least 960x540 (issue 14)
        frames, durations = [], []
        for f in ImageSequence.Iterator(im):
            frames.append(np.asarray(f.convert("RGB"), dtype=np.int16))
            durations.append(f.info.get("duration"))
    # 10 periods of 2 ms a frame; the GIF writer merges identical consecutive frames and adds up their delays
    assert all(d % 20 == 0 for d in durations) and sum(durations) == 20 * rec.frames
    # something moves: every pair of consecutive frames differs
    assert all(np.abs(a - b).max() > 0 for a, b in zip(frames, frames[1:]))
    # the object (drawn by its orange twin) is in the picture
    first = frames[0]
    orange = (first[:, :, 0] > 150) & (first[:, :, 1] > 50) & (first[:, :, 1] < 150) & (first[:, :, 2] < 60)
    assert orange.sum() > 5
    # the visual twins do not change the physics
    assert _throw(profile) == with_rec


def test_save_errors(tmp_path):
    rec = VideoRecorder()
    with pytest.raises(FlickctlError):
        rec.save(tmp_path / "empty.gif")
    # a missing folder is refused up front by run_throws (--video, tests/test_output_paths.py), not here
