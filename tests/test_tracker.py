"""Tracker file reading: own fixtures (tests/fixtures/tracker) and, where present, real files in ../shared/data."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flickctl.errors import FlickctlError
from flickctl.services.tracker import Track, TrackerError, flight_parabola, read_table, read_tracker, read_trk

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "tracker"
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "tracker"

# the truth behind fixtures/flight.trk (also written in the file's leading comment)
FLIGHT_COORDS = dict(xorigin=412.5, yorigin=388.25, angle=0.1, xscale=850.0, yscale=845.5)
FLIGHT_DT = 1.0 / 240.0
FLIGHT_X0, FLIGHT_Z0 = 0.10, 0.05
FLIGHT_ABC = (-2.18, 0.9, 0.02)
FLIGHT_FRAMES = [n for n in range(25) if n != 7]


def shared(name: str) -> Path:
    path = SHARED / name
    if not path.is_file():
        pytest.skip(f"real Tracker file {path} is absent (no ../shared/data checkout)")
    return path


def write(tmp_path: Path, name: str, text: str, newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode("utf-8"))
    return path


# ---------------------------------------------------------------------------------------------------- .trk fixtures


def test_flight_trk_pixels_to_world_and_times():
    track = read_trk(FIXTURES / "flight.trk")
    assert track.name == "ball"
    assert track.source == str(FIXTURES / "flight.trk")
    frames = np.array(FLIGHT_FRAMES)
    np.testing.assert_allclose(track.t, frames * FLIGHT_DT, rtol=0, atol=1e-12)
    xf = 0.01 + 1.5 * track.t
    a, b, c = FLIGHT_ABC
    np.testing.assert_allclose(track.x, FLIGHT_X0 + xf, rtol=0, atol=1e-9)
    np.testing.assert_allclose(track.y, FLIGHT_Z0 + a * xf**2 + b * xf + c, rtol=0, atol=1e-9)


def test_flight_trk_parabola_in_flick_frame():
    parabola, rms = flight_parabola(read_trk(FIXTURES / "flight.trk"), x0=FLIGHT_X0, z0=FLIGHT_Z0)
    for got, want in zip((parabola.a, parabola.b, parabola.c), FLIGHT_ABC):
        assert got == pytest.approx(want, abs=1e-6)
    assert rms < 1e-9
    a, b, c = FLIGHT_ABC
    assert parabola.max_height == pytest.approx(c - b * b / (4 * a), abs=1e-6)
    assert parabola.range == pytest.approx((-b - math.sqrt(b * b - 4 * a * c)) / (2 * a), abs=1e-6)


def test_flight_trk_matches_the_readme_formula_for_one_mark():
    # frame 0 pixel values straight from the file, converted by hand
    import xml.etree.ElementTree as ET

    root = ET.parse(FIXTURES / "flight.trk").getroot()
    frame_data = "org.opensourcephysics.cabrillo.tracker.PointMass$FrameData"
    entry = root.find(f".//property[@name='[0]']/object[@class='{frame_data}']")
    px, py = (float(entry.find(f"property[@name='{k}']").text) for k in ("x", "y"))
    co = FLIGHT_COORDS
    u = (px - co["xorigin"]) / co["xscale"]
    v = -(py - co["yorigin"]) / co["yscale"]
    ang = co["angle"]
    track = read_trk(FIXTURES / "flight.trk")
    assert track.x[0] == pytest.approx(math.cos(ang) * u + math.sin(ang) * v, abs=1e-12)
    assert track.y[0] == pytest.approx(-math.sin(ang) * u + math.cos(ang) * v, abs=1e-12)


def test_moving_trk_clip_steps_start_time_and_per_frame_origin():
    track = read_trk(FIXTURES / "moving.trk", track="ball")
    # frames 1 (before the clip), 3 (between steps) and 14 (after the clip) are not clip steps
    np.testing.assert_allclose(track.t, [0.50, 0.52, 0.54, 0.56], atol=1e-12)  # clipcontrol delta_t 10 ms wins
    # frames 2, 4 use the origin of entry [0]; frames 6, 8 the origin of entry [6]
    np.testing.assert_allclose(track.x, [0.2, 0.3, 0.4, 0.5], atol=1e-12)
    np.testing.assert_allclose(track.y, [0.2, 0.3, 0.4, 0.5], atol=1e-12)


def test_moving_trk_default_is_first_point_mass_and_models_are_not_tracks():
    assert read_trk(FIXTURES / "moving.trk").name == "scoop"
    with pytest.raises(TrackerError, match=r"'model' is a DynamicParticle, not a point-mass track.*'scoop', 'ball'"):
        read_trk(FIXTURES / "moving.trk", track="model")
    with pytest.raises(TrackerError, match=r"'nope' is not in the file"):
        read_trk(FIXTURES / "moving.trk", track="nope")


def test_trk_without_point_mass():
    with pytest.raises(TrackerError) as info:
        read_trk(FIXTURES / "no_pointmass.trk")
    err = info.value
    assert isinstance(err, FlickctlError) and err.exit_code == 2
    assert err.file == str(FIXTURES / "no_pointmass.trk")
    assert "has no point-mass track; tracks found: 'axes' (CoordAxes), 'tape A' (TapeMeasure)" in err.reason
    assert "'model A' (DynamicParticle)" in err.reason


def test_trk_errors_missing_file_not_xml_zip(tmp_path):
    with pytest.raises(TrackerError, match="no such file") as info:
        read_trk(tmp_path / "absent.trk")
    assert info.value.file == str(tmp_path / "absent.trk")
    with pytest.raises(TrackerError, match="not XML"):
        read_trk(write(tmp_path, "bad.trk", "<object><property>"))
    with pytest.raises(TrackerError, match="no TrackerPanel"):
        read_trk(write(tmp_path, "other.xml", "<object class='x.Y'/>"))
    with pytest.raises(TrackerError, match="zipped"):
        read_tracker(write(tmp_path, "p.trz", "PK\x03\x04rest"))


def test_track_arrays_are_read_only_copies():
    track = read_trk(FIXTURES / "flight.trk")
    with pytest.raises(ValueError):
        track.x[0] = 1.0
    part = track.between(0.01, 0.05)
    assert part.t.min() >= 0.01 and part.t.max() <= 0.05 and len(part) == 9


# ------------------------------------------------------------------------------------------------- table fixtures


def test_table_tab_finds_columns_by_name_and_drops_unmarked_rows():
    track = read_table(FIXTURES / "table_tab.txt")
    assert track.name == "ball"
    np.testing.assert_allclose(track.t, [0.0, 0.01, 0.02, 0.04])
    np.testing.assert_allclose(track.x, [0.100, 0.115, 0.130, 0.160])  # x is the third column, after vx
    np.testing.assert_allclose(track.y, [0.050, 0.062, 0.072, 0.086])


def test_table_semicolon_decimal_comma_multi_crlf():
    ball = read_table(FIXTURES / "table_semicolon.txt")
    assert ball.name == "ball"
    np.testing.assert_allclose(ball.t, [0.0, 0.01, 0.03, 0.04])
    np.testing.assert_allclose(ball.x, [0.100, 0.115, 0.145, 0.160])
    np.testing.assert_allclose(ball.y, [0.050, 0.062, 0.078, 0.086])
    scoop = read_tracker(FIXTURES / "table_semicolon.txt", track="scoop")
    np.testing.assert_allclose(scoop.t, [0.0, 0.01, 0.02, 0.04])
    np.testing.assert_allclose(scoop.y, [0.0, 0.001, 0.002, 0.004])
    with pytest.raises(TrackerError, match=r"'cup' is not in the table; tracks found: 'ball', 'scoop'"):
        read_table(FIXTURES / "table_semicolon.txt", track="cup")


@pytest.mark.parametrize(
    "text",
    [
        "mass A\nt,x,y,\n0.2,3,4,\n0.0,1,2,\n0.1,2,3,\n",  # comma, unsorted
        "t (s) x (m) y (m)\n0.2 3 4\n0.0 1 2\n\n0.1 2 3\n0.3\n",  # whitespace, units, short row dropped
        "#multi:\nmass A\t\nt\ty\tx\n0.2\t4\t3\n0.0\t2\t1\n0.1\t3\t2\n",  # y before x
    ],
)
def test_table_delimiters_and_sorting(tmp_path, text):
    track = read_tracker(write(tmp_path, "table.txt", text, newline="\r\n"))
    np.testing.assert_allclose(track.t, [0.0, 0.1, 0.2])
    np.testing.assert_allclose(track.x, [1, 2, 3])
    np.testing.assert_allclose(track.y, [2, 3, 4])


def test_table_without_name_line_is_named_after_the_file(tmp_path):
    assert read_table(write(tmp_path, "drop7.txt", "t\tx\ty\n0\t0\t0\n1\t1\t1\n2\t2\t2\n")).name == "drop7"


def test_table_errors(tmp_path):
    with pytest.raises(TrackerError, match=r"no header line with columns t, x, y \(missing y\)"):
        read_table(write(tmp_path, "a.txt", "ball\nt\tx\tvx\n0\t1\t2\n"))
    with pytest.raises(TrackerError, match="not a number") as info:
        read_table(write(tmp_path, "b.txt", "t\tx\ty\n0\t1\t2\n1\tabc\t2\n"))
    assert info.value.field == "line 3"
    with pytest.raises(TrackerError, match=r"has 2 marked frames; at least 3"):
        read_table(write(tmp_path, "c.txt", "t\tx\ty\n0\t1\t2\n1\t\t\n2\t3\t4\n"))
    with pytest.raises(TrackerError, match="is not a Tracker data table"):
        read_tracker(write(tmp_path, "d.txt", "hello world\n"))
    with pytest.raises(TrackerError, match="no such file"):
        read_tracker(tmp_path / "e.txt")


def test_flight_parabola_needs_three_points():
    track = Track("p", np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([0.0, 1.0]), "mem")
    with pytest.raises(TrackerError, match="three points"):
        flight_parabola(track)


# ----------------------------------------------------------------------------------------------------- real files


def test_real_car_trk():
    track = read_trk(shared("car.trk"))
    assert track.name == "masa A"
    assert len(track) == 53  # frames 0..52, every frame of the 53-frame clip marked
    dt = np.diff(track.t)
    assert np.all(dt > 0)
    np.testing.assert_allclose(dt, 1.0 / 240.0, rtol=1e-9)  # delta_t 4.1666... ms
    assert track.t[0] == 0.0 and track.t[-1] == pytest.approx(52 / 240.0)
    assert np.all(np.abs(track.x) < 0.2) and np.all(np.abs(track.y) < 0.2)  # a small looping track, metres
    assert read_tracker(shared("car.trk"), track="masa A").t.size == 53


def test_real_protractor_trk_has_only_single_mark_point_masses():
    with pytest.raises(TrackerError) as info:
        read_trk(shared("protractor.trk"))
    reason = info.value.reason
    assert "'mass A' has 1 marked frame" in reason
    assert "'mass A' (1 marked), 'mass B' (1 marked)" in reason
    with pytest.raises(TrackerError, match="'protractor A' is a Protractor"):
        read_trk(shared("protractor.trk"), track="protractor A")


def test_real_exported_table():
    path = shared("export-table-t-x-y.txt")
    track = read_tracker(path)
    assert track.name == "mass_A"
    assert read_table(path, track="mass_A").t.size == len(track) == 109
    np.testing.assert_allclose(np.diff(track.t), 0.01, atol=1e-9)
    assert (track.t[0], track.x[0], track.y[0]) == (0.0, 0.71009, 0.48051)
    assert (track.t[-1], track.x[-1], track.y[-1]) == (1.08, -0.64808, 0.44884)
