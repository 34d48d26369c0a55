"""Read point-mass tracks from Tracker (Open Source Physics video analysis) files.

Two inputs are understood:

* a Tracker project file (``.trk``, OSP XMLControl XML): :func:`read_trk`;
* a data table exported from Tracker (tab, comma, semicolon or whitespace delimited): :func:`read_table`.

:func:`read_tracker` picks one of them by looking at the file's content. All three return a :class:`Track`: times in
seconds and positions in Tracker's world units (the project calibrates Tracker in metres), frames without a mark
dropped, sorted by time. :func:`flight_parabola` turns a track into the paper's flight parabola z = a·x² + b·x + c in
the flick frame.

How a project file stores a point-mass track (Tracker/OSP sources):

* ``tracks`` holds one ``item`` per track; a point mass is an ``object`` of class
  ``org.opensourcephysics.cabrillo.tracker.PointMass`` whose ``framedata`` array has entry ``[n]`` for each marked
  video frame n, with ``x``, ``y`` in image pixels. Subclasses that Tracker computes (``DynamicParticle``,
  ``CenterOfMass``, ...) are models, not measurements, and are not point-mass tracks here.
* Time of frame n [ms]: ``videoclip.starttime + (n - videoclip.startframe) * clipcontrol.delta_t``. ``delta_t`` is the
  duration of one video frame (not of one step); when the clip control has none, an image video's own ``delta_t`` is
  used, else Tracker's default of 100 ms. ``starttime`` defaults to 0 and ``startframe`` to 0. Only the clip's step
  frames are kept (``startframe + k·stepsize`` for k < ``stepcount``), as in Tracker's own data table: marks on
  frames outside the clip or between steps are not shown by Tracker and are dropped here too.
* Pixels to world: the ``coords`` ImageCoordSystem ``framedata`` (one entry ``[0]`` when origin, angle and scale are
  all fixed, else one per frame; a frame without an entry uses the latest earlier one)::

      u = (px - xorigin) / xscale          v = -(py - yorigin) / yscale
      x = cos(angle)·u + sin(angle)·v      y = -sin(angle)·u + cos(angle)·v
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flickctl.domain.ballistics import Parabola, fit_parabola
from flickctl.errors import FlickctlError

__all__ = [
    "TrackerError",
    "Track",
    "read_trk",
    "read_table",
    "read_tracker",
    "flight_parabola",
]

MIN_POINTS = 3
DEFAULT_FRAME_MS = 100.0  # Tracker's frame duration when neither the clip control nor the video gives one

_TRACKER_PKG = "org.opensourcephysics.cabrillo.tracker."
_POINT_MASS_CLASS = "PointMass"


class TrackerError(FlickctlError):
    """A Tracker file that cannot be read, or that holds no usable point-mass track."""


@dataclass(frozen=True, eq=False)
class Track:
    """One point-mass track: ``t`` [s], ``x``, ``y`` [world units, m], sorted by ``t``, unmarked frames dropped.

    ``source`` is the file the track was read from. The arrays are read-only. (``eq=False``: arrays do not compare
    to a single truth value, so tracks compare by identity.)
    """

    name: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    source: str

    def __post_init__(self):
        arrays = []
        for label in ("t", "x", "y"):
            a = np.array(getattr(self, label), dtype=float)  # a copy: the caller's array stays theirs
            if a.ndim != 1:
                raise ValueError(f"Track.{label} must be one-dimensional")
            a.setflags(write=False)
            object.__setattr__(self, label, a)
            arrays.append(a)
        if not arrays[0].shape == arrays[1].shape == arrays[2].shape:
            raise ValueError("Track.t, Track.x and Track.y must have the same length")

    def __len__(self) -> int:
        return int(self.t.size)

    def between(self, t_min: float | None = None, t_max: float | None = None) -> Track:
        """The points with ``t_min <= t <= t_max`` (either bound may be omitted), e.g. to keep only the flight."""
        keep = np.ones(self.t.shape, dtype=bool)
        if t_min is not None:
            keep &= self.t >= t_min
        if t_max is not None:
            keep &= self.t <= t_max
        return Track(self.name, self.t[keep], self.x[keep], self.y[keep], self.source)


def _make_track(name: str, t, x, y, source: str) -> Track:
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    order = np.argsort(t, kind="stable")
    return Track(name, t[order], x[order], y[order], source)


def _read_bytes(path) -> tuple[Path, bytes]:
    p = Path(os.fspath(path))
    if not p.exists():
        raise TrackerError("no such file", file=str(p))
    if not p.is_file():
        raise TrackerError("is not a file", file=str(p))
    try:
        return p, p.read_bytes()
    except OSError as exc:
        raise TrackerError(f"cannot be read ({exc.strerror or exc})", file=str(p)) from exc


def _too_few(name: str, count: int, file: str, others: str = "") -> TrackerError:
    reason = (
        f"track {name!r} has {count} marked frame{'' if count == 1 else 's'}; "
        f"at least {MIN_POINTS} are needed{others}"
    )
    return TrackerError(reason, file=file)


# --------------------------------------------------------------------------------------------------------------------
# Tracker project files (OSP XMLControl)
# --------------------------------------------------------------------------------------------------------------------


def _short_class(obj: ET.Element) -> str:
    cls = obj.get("class", "")
    return cls.rsplit(".", 1)[-1]


def _props(obj: ET.Element) -> dict[str, ET.Element]:
    """The direct ``property`` children of an ``object`` element by name (the first one of each name)."""
    out: dict[str, ET.Element] = {}
    for prop in obj.findall("property"):
        out.setdefault(prop.get("name", ""), prop)
    return out


def _child_object(prop: ET.Element | None) -> ET.Element | None:
    return None if prop is None else prop.find("object")


def _number(prop: ET.Element | None) -> float | None:
    """A ``double``/``int`` property as a float; None when absent, empty or not a number."""
    if prop is None or prop.text is None:
        return None
    text = prop.text.strip().replace(",", ".")
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _boolean(prop: ET.Element | None, default: bool) -> bool:
    if prop is None or prop.text is None:
        return default
    return prop.text.strip().lower() == "true"


def _string(prop: ET.Element | None) -> str | None:
    return None if prop is None or prop.text is None else prop.text


_INDEX = re.compile(r"^\[(\d+)\]$")


def _indexed_objects(array_prop: ET.Element | None) -> dict[int, ET.Element]:
    """Entries ``[n]`` of an OSP object array (missing entries are simply absent) -> ``{n: object element}``."""
    out: dict[int, ET.Element] = {}
    if array_prop is None:
        return out
    for prop in array_prop.findall("property"):
        m = _INDEX.match(prop.get("name", ""))
        obj = prop.find("object")
        if m and obj is not None:
            out[int(m.group(1))] = obj
    return out


def _find_panel(root: ET.Element) -> ET.Element | None:
    if root.tag == "object" and _short_class(root) == "TrackerPanel":
        return root
    for obj in root.iter("object"):
        if _short_class(obj) == "TrackerPanel":
            return obj
    return None


class _Clip:
    """The clip's step frames and the time of a frame."""

    def __init__(self, panel: dict[str, ET.Element]):
        clip = _child_object(panel.get("videoclip"))
        cp = _props(clip) if clip is not None else {}
        control = _child_object(panel.get("clipcontrol"))
        cc = _props(control) if control is not None else {}
        video = _child_object(cp.get("video"))
        vp = _props(video) if video is not None else {}

        self.start_frame = int(_number(cp.get("startframe")) or 0)
        self.step_size = max(1, abs(int(_number(cp.get("stepsize")) or 1)))
        count = _number(cp.get("stepcount"))
        self.step_count = int(count) if count is not None and count >= 1 else None
        self.start_ms = _number(cp.get("starttime")) or 0.0
        dt = _number(cc.get("delta_t"))
        if dt is None or dt <= 0:
            dt = _number(vp.get("delta_t"))
        if dt is None or dt <= 0:
            dt = DEFAULT_FRAME_MS
        self.frame_ms = dt

    def is_step(self, n: int) -> bool:
        k, rem = divmod(n - self.start_frame, self.step_size)
        return k >= 0 and rem == 0 and (self.step_count is None or k < self.step_count)

    def seconds(self, n: int) -> float:
        return (self.start_ms + (n - self.start_frame) * self.frame_ms) / 1000.0


class _Coords:
    """Image pixels -> world units, per frame."""

    _FIELDS = ("xorigin", "yorigin", "angle", "xscale", "yscale")
    _DEFAULTS = (0.0, 0.0, 0.0, 1.0, 1.0)

    def __init__(self, panel: dict[str, ET.Element], file: str):
        coords = _child_object(panel.get("coords"))
        cp = _props(coords) if coords is not None else {}
        entries = _indexed_objects(cp.get("framedata"))
        frames = sorted(entries)
        rows: list[tuple[float, ...]] = []
        previous: tuple[float, ...] = self._DEFAULTS
        for n in frames:
            p = _props(entries[n])
            row = tuple(
                v if (v := _number(p.get(f))) is not None else previous[i] for i, f in enumerate(self._FIELDS)
            )
            if row[3] == 0 or row[4] == 0:
                raise TrackerError(f"coordinate system has a zero scale at frame {n}", file=file, field="coords")
            rows.append(row)
            previous = row
        if not rows:
            frames, rows = [0], [self._DEFAULTS]
        table = np.array(rows, dtype=float)
        # a fixed quantity has one value for every frame: Tracker writes it into every entry; use the first
        fixed = {
            (0, 1): _boolean(cp.get("fixedorigin"), True),
            (2,): _boolean(cp.get("fixedangle"), True),
            (3, 4): _boolean(cp.get("fixedscale"), True),
        }
        for cols, is_fixed in fixed.items():
            if is_fixed:
                for c in cols:
                    table[:, c] = table[0, c]
        self._frames = np.array(frames)
        self._table = table

    def to_world(self, frames: np.ndarray, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # entry for each frame: that frame's, else the latest earlier one (frames before the first use the first)
        idx = np.searchsorted(self._frames, frames, side="right") - 1
        idx = np.clip(idx, 0, len(self._frames) - 1)
        xo, yo, angle, xs, ys = self._table[idx].T
        u = (px - xo) / xs
        v = -(py - yo) / ys
        c, s = np.cos(angle), np.sin(angle)
        return c * u + s * v, -s * u + c * v


def _marks(track_obj: ET.Element) -> list[tuple[int, float, float]]:
    out = []
    entries = _indexed_objects(_props(track_obj).get("framedata"))
    for n, obj in sorted(entries.items()):
        p = _props(obj)
        x, y = _number(p.get("x")), _number(p.get("y"))
        if x is not None and y is not None:
            out.append((n, x, y))
    return out


def read_trk(path, track: str | None = None) -> Track:
    """The point-mass track ``track`` (default: the first one) of a Tracker project file, in world units and seconds."""
    p, data = _read_bytes(path)
    file = str(p)
    if data[:2] == b"PK":
        raise TrackerError("is a zipped Tracker project (.trz); unzip it and read the .trk inside", file=file)
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise TrackerError(f"is not a Tracker project file (not XML: {exc})", file=file) from exc
    panel_obj = _find_panel(root)
    if panel_obj is None:
        raise TrackerError("is not a Tracker project file (no TrackerPanel object)", file=file)
    panel = _props(panel_obj)

    tracks: list[tuple[str, str, ET.Element]] = []  # (name, short class, object)
    tracks_prop = panel.get("tracks")
    if tracks_prop is not None:
        for item in tracks_prop.findall("property"):
            obj = item.find("object")
            if obj is None:
                continue
            name = _string(_props(obj).get("name")) or "(unnamed)"
            tracks.append((name, _short_class(obj), obj))
    point_masses = [t for t in tracks if t[1] == _POINT_MASS_CLASS and t[2].get("class", "").startswith(_TRACKER_PKG)]

    def listing(items) -> str:
        return ", ".join(f"{n!r} ({c})" for n, c, _ in items) or "none"

    if not point_masses:
        raise TrackerError(f"has no point-mass track; tracks found: {listing(tracks)}", file=file)
    if track is None:
        name, _, obj = point_masses[0]
    else:
        matches = [t for t in point_masses if t[0] == track]
        if not matches:
            others = [t for t in tracks if t[0] == track]
            what = f"is a {others[0][1]}, not a point-mass track" if others else "is not in the file"
            names = ", ".join(repr(n) for n, _, _ in point_masses)
            raise TrackerError(f"track {track!r} {what}; point-mass tracks found: {names}", file=file)
        name, _, obj = matches[0]

    clip = _Clip(panel)
    marks = [m for m in _marks(obj) if clip.is_step(m[0])]
    if len(marks) < MIN_POINTS:
        counts = ", ".join(f"{n!r} ({sum(clip.is_step(m[0]) for m in _marks(o))} marked)" for n, _, o in point_masses)
        raise _too_few(name, len(marks), file, f"; point-mass tracks found: {counts}")
    frames = np.array([m[0] for m in marks])
    px = np.array([m[1] for m in marks])
    py = np.array([m[2] for m in marks])
    x, y = _Coords(panel, file).to_world(frames, px, py)
    t = np.array([clip.seconds(int(n)) for n in frames])
    return _make_track(name, t, x, y, file)


# --------------------------------------------------------------------------------------------------------------------
# Exported data tables
# --------------------------------------------------------------------------------------------------------------------

_DELIMITERS = ("\t", ";", ",", None)  # None: runs of whitespace
_UNIT = re.compile(r"\s*[\(\[][^\)\]]*[\)\]]\s*$")  # "x (m)", "t [s]"
_UNITS_ANYWHERE = re.compile(r"\s*[\(\[][^\)\]]*[\)\]]")


def _split(line: str, delim: str | None) -> list[str]:
    cells = line.split() if delim is None else line.split(delim)
    return [c.strip() for c in cells]


def _column_name(cell: str) -> str:
    return _UNIT.sub("", cell.strip().strip('"')).strip()


def _decode(data: bytes) -> str:
    for enc in ("utf-8-sig", "cp1252"):
        try:
            return data.decode(enc)
        except UnicodeDecodeError:
            continue
    return data.decode("latin-1")


def read_table(path, track: str | None = None) -> Track:
    """The track ``track`` (default: the first) of a data table exported from Tracker.

    Layout: optional ``#...`` lines (e.g. ``#multi:``), an optional line with the track name(s), a header line naming
    the columns (``t``, ``x``, ``y`` found by name, units in brackets allowed, trailing delimiter allowed), then rows.
    The delimiter (TAB, ``;``, ``,`` or whitespace) is detected from the header line; with any delimiter other than
    ``,`` a decimal comma is accepted. Rows with an empty ``t``, ``x`` or ``y`` (frames without a mark) are dropped.
    Several tracks side by side: the name line marks where each track's columns start.
    With whitespace as delimiter, empty cells cannot be told apart: rows too short for the columns are dropped.
    """
    p, data = _read_bytes(path)
    file = str(p)
    if b"\x00" in data[:4096]:
        raise TrackerError("is not a Tracker data table (binary file)", file=file)
    lines = _decode(data).splitlines()

    header_at = None
    delim: str | None = None
    header: list[str] = []
    content = [(i, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    wanted = {"t", "x", "y"}
    best: set[str] = set()
    for pos, (_line_no, ln) in enumerate(content[:10]):
        for d in _DELIMITERS:
            # with whitespace as delimiter, "x (m)" would fall apart: drop units before splitting
            names = [_column_name(c) for c in _split(_UNITS_ANYWHERE.sub("", ln) if d is None else ln, d)]
            if wanted <= set(names):
                header_at, delim, header = pos, d, names
                break
            if len(wanted & set(names)) > len(best):
                best = wanted & set(names)
        if header_at is not None:
            break
    if header_at is None:
        missing = wanted - best
        raise TrackerError(
            f"is not a Tracker data table: no header line with columns t, x, y (missing {', '.join(sorted(missing))})",
            file=file,
        )

    # track names: the line just above the header; several names mark where each track's columns begin
    blocks: list[tuple[str, int, int]] = []  # (name, first column, end column)
    if header_at > 0:
        name_line = content[header_at - 1][1]
        if delim is None:
            name_cells = [(0, name_line.strip())]
        else:
            name_cells = [(j, c) for j, c in enumerate(_split(name_line, delim)) if c]
        for k, (j, c) in enumerate(name_cells):
            end = name_cells[k + 1][0] if k + 1 < len(name_cells) else len(header)
            blocks.append((c.strip('"'), j, end))
    if track is None:
        name, lo, hi = blocks[0] if blocks else (p.stem, 0, len(header))
    else:
        matches = [b for b in blocks if b[0] == track]
        if not matches:
            found = ", ".join(repr(b[0]) for b in blocks) or "none (no track-name line)"
            raise TrackerError(f"track {track!r} is not in the table; tracks found: {found}", file=file)
        name, lo, hi = matches[0]

    columns: dict[str, int] = {}
    absent: list[str] = []
    for col in ("t", "x", "y"):
        where = [j for j in range(lo, min(hi, len(header))) if header[j] == col]
        if not where and col == "t":  # a shared time column at the left of a multi-track table
            where = [j for j, h in enumerate(header) if h == "t"]
        if not where:
            absent.append(col)
        else:
            columns[col] = where[0]
    if absent:
        raise TrackerError(
            f"track {name!r} has no {', '.join(absent)} column{'s' if len(absent) > 1 else ''}", file=file
        )

    decimal_comma = delim != ","
    need = max(columns.values()) + 1
    rows = []
    for i, ln in content[header_at + 1 :]:
        cells = _split(ln, delim)
        if len(cells) < need:
            if delim is None:
                continue
            cells = cells + [""] * (need - len(cells))
        values = []
        for col in ("t", "x", "y"):
            cell = cells[columns[col]].strip('"')
            if not cell:
                break
            if decimal_comma:
                cell = cell.replace(",", ".")
            try:
                v = float(cell)
            except ValueError:
                raise TrackerError(
                    f"{col} value {cells[columns[col]]!r} is not a number", file=file, field=f"line {i + 1}"
                ) from None
            if not math.isfinite(v):
                break
            values.append(v)
        if len(values) == 3:
            rows.append(values)
    if len(rows) < MIN_POINTS:
        raise _too_few(name, len(rows), file)
    arr = np.array(rows, dtype=float)
    return _make_track(name, arr[:, 0], arr[:, 1], arr[:, 2], file)


# --------------------------------------------------------------------------------------------------------------------


def read_tracker(path, track: str | None = None) -> Track:
    """A point-mass track from a Tracker project file (XML) or an exported data table, chosen by the file's content."""
    p, data = _read_bytes(path)
    head = data[:512].lstrip(b"\xef\xbb\xbf \t\r\n")
    if head.startswith(b"<") or head.startswith(b"PK"):
        return read_trk(p, track)
    return read_table(p, track)


def flight_parabola(track: Track, x0: float = 0.0, z0: float = 0.0) -> tuple[Parabola, float]:
    """Fit z = a·x² + b·x + c in the flick frame to a track: x = track.x - x0, z = track.y - z0.

    Returns the parabola and the RMS residual [m]. Every point of the track is fitted: a Tracker track usually also
    holds the frames before the release (object still in the scoop) and after landing, and no rule for cutting them
    off is reliable across recordings, so trim the track first, e.g. ``track.between(t_release, t_landing)``.
    """
    x = np.asarray(track.x, dtype=float) - x0
    z = np.asarray(track.y, dtype=float) - z0
    try:
        return fit_parabola(x, z)
    except ValueError as exc:
        raise TrackerError(f"track {track.name!r}: {exc}", file=track.source) from exc
