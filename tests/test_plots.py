"""Side-view throw plots from synthetic results (no physics)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from PIL import Image

from flickctl.domain.ballistics import fit_parabola, parabola_from_height_range
from flickctl.domain.profile import load_profile
from flickctl.services.plots import plot_throw


@pytest.fixture(scope="module")
def profile():
    return load_profile("profiles/lab.yaml").profile


def _result(seed: int, height: float, range_: float, outcome: str) -> dict:
    par = parabola_from_height_range(height, range_, c=0.02)
    x = np.linspace(0.0, range_, 60)
    z = par.z(x)
    t = np.linspace(0.0, 0.6, x.size)
    fitted, _ = fit_parabola(x, z)
    return {
        "outcome": outcome,
        "seed": seed,
        "max_height_m": height,
        "range_m": range_,
        "landing_x_m": range_,
        "parabola": fitted.as_dict(),
        "path": [(float(a), float(b), 0.0, float(c)) for a, b, c in zip(t, x, z)],
    }


def test_plot_writes_a_png(profile, tmp_path):
    results = [
        _result(0, 0.60, 1.15, "in_bucket"),
        _result(1, 0.45, 0.95, "short"),
        {"outcome": "scoop_failed", "seed": 2, "parabola": None, "path": []},
        {"outcome": "dropped", "seed": 3},
    ]
    target = parabola_from_height_range(0.60, 1.15)
    xs = np.linspace(0.0, 1.15, 50)
    predicted = [(float(x), float(z)) for x, z in zip(xs, target.z(xs))]
    out = plot_throw(profile, results, tmp_path / "throws.png", predicted=predicted, title="synthetic")
    assert out == tmp_path / "throws.png"
    assert out.stat().st_size > 10_000
    with Image.open(out) as im:
        assert im.format == "PNG"
        w, h = im.size
        assert w > 400 and h > 200
        im.verify()


def test_plot_without_flights_or_prediction(profile, tmp_path):
    out = plot_throw(profile, [{"outcome": "scoop_failed", "seed": 7}], str(tmp_path / "none.png"))
    with Image.open(out) as im:
        assert im.format == "PNG"


def test_matplotlib_is_not_imported_with_the_module():
    import subprocess

    code = "import flickctl.services.plots, sys; print('matplotlib' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"
