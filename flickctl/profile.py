"""Cell profiles: pydantic v2 models of a scoop-and-flick cell, loaded from YAML.

Every field is SI inside the code. YAML may give a plain number (SI) or a unit string ("50 cm", "24 g", "20 deg").
All models forbid unknown keys, so a typo is an error that names the field rather than a silently ignored setting.

Frames: the *flick frame* has its origin on the table surface at the flick point, x toward the buckets, z up,
y completing a right-handed frame. The *finger frame* has its origin on the motors' common axis (the TCP), with the
same axes as the flick frame.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import ProfileError
from .units import (
    parse_quantity,
    Acceleration,
    Angle,
    Damping,
    Inertia,
    Length,
    Mass,
    Speed,
    Stiffness,
    Time,
    Torque,
)

DEFAULT_PROFILE = Path("profiles") / "lab.yaml"
PROFILE_ENV = "FLICKCTL_PROFILE"

PositiveLength = Annotated[Length, Field(gt=0)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class Bar(_Model):
    x: PositiveLength = Field(description="Distance of the bar's centre line from the flick point along x [m].")
    height: PositiveLength = Field(description="Height of the bar's top above the table [m] (paper: 0.50 m).")
    thickness: PositiveLength = Field(0.02, description="Thickness of the bar along x [m].")


class Bucket(_Model):
    name: str = Field(min_length=1, description="Name used on the command line (--bucket NAME).")
    range: PositiveLength = Field(description="Distance of the bucket's centre from the flick point along x [m].")
    opening_diameter: PositiveLength = Field(description="Inner diameter of the bucket's opening [m].")
    rim_height: Annotated[Length, Field(ge=0)] = Field(description="Height of the rim above the table [m].")


class Cell(_Model):
    table_height: PositiveLength = Field(
        0.75, description="Height of the table top above the floor [m]; the flick frame's z = 0 is the table top."
    )
    bar: Bar = Field(description="The horizontal bar the object must clear.")
    buckets: list[Bucket] = Field(min_length=1, description="Target buckets, beyond the bar.")

    @model_validator(mode="after")
    def _buckets_beyond_bar(self) -> Cell:
        names = [b.name for b in self.buckets]
        if len(set(names)) != len(names):
            raise ValueError(f"bucket names must be unique, got {names}")
        for b in self.buckets:
            if b.range - b.opening_diameter / 2 <= self.bar.x + self.bar.thickness / 2:
                raise ValueError(
                    f"bucket {b.name!r} at {b.range:.3f} m (opening {b.opening_diameter:.3f} m) is not beyond "
                    f"the bar at {self.bar.x:.3f} m"
                )
        return self

    def bucket(self, name: str) -> Bucket:
        for b in self.buckets:
            if b.name == name:
                return b
        raise ProfileError(
            f"unknown bucket {name!r}; this cell has {', '.join(b.name for b in self.buckets)}", field="cell.buckets"
        )


class Arm(_Model):
    max_speed: Annotated[Speed, Field(gt=0)] = Field(description="Largest horizontal TCP speed the arm may command.")
    max_acceleration: Annotated[Acceleration, Field(gt=0)] = Field(description="Horizontal TCP acceleration limit.")
    follow_through: Annotated[Time, Field(ge=0)] = Field(
        0.2, description="Time the arm holds its speed after the flick command before decelerating (paper: 0.2 s)."
    )
    approach_speed: Annotated[Speed, Field(gt=0)] = Field(
        0.3, description="Horizontal speed at which the fingertip slides into the object (the scoop)."
    )
    object_offset: PositiveLength = Field(
        0.12, description="Distance along x from the object's near edge to the flick point at the start of a throw."
    )
    start_gap: PositiveLength = Field(
        0.03, description="Distance along x from the fingertip edge to the object's near edge at the start."
    )


class FiveBar(_Model):
    """A parallelogram five-bar: both motors on one axis (the TCP).

    Motor 1 drives the proximal link (length ``proximal``) at absolute angle θ1. Motor 2 drives a crank (length
    ``crank``) at absolute angle θ2; the coupler and the distal link close the parallelogram, so the distal link is
    parallel to the crank and its absolute angle is θ2. The distal link carries the L-shaped fingertip.
    """

    proximal: PositiveLength = Field(0.05, description="Proximal link, motor-1 axis to the elbow [m].")
    crank: PositiveLength = Field(0.035, description="Motor-2 crank (and coupler offset) [m].")
    distal: PositiveLength = Field(0.05, description="Elbow to the fingertip's inner corner along the distal link [m].")
    blade_length: PositiveLength = Field(0.05, description="Inner corner to the blade's leading edge [m].")
    blade_angle: Angle = Field(
        math.radians(-10.0), description="Angle β from the distal link's direction to the blade's direction [rad]."
    )
    wall_angle: Angle = Field(
        math.radians(90.0), description="Angle between the blade and the fingertip's inner wall (the L) [rad]."
    )
    blade_thickness: PositiveLength = Field(0.0035, description="Blade thickness including its collision margin [m].")
    width: PositiveLength = Field(0.05, description="Fingertip width along y [m].")
    wall_height: PositiveLength = Field(0.02, description="Height of the fingertip's inner wall above the blade [m].")
    link_mass: Annotated[Mass, Field(gt=0)] = Field(0.02, description="Mass of the proximal link [kg].")
    distal_mass: Annotated[Mass, Field(gt=0)] = Field(0.03, description="Mass of the distal link with fingertip [kg].")


class Gains(_Model):
    p_low: Annotated[Stiffness, Field(gt=0)] = Field(12.0, description="P gain before (α_s, δ_s) [N·m/rad].")
    p_high: Annotated[Stiffness, Field(gt=0)] = Field(48.0, description="P gain past (α_s, δ_s) [N·m/rad].")
    d: Annotated[Damping, Field(ge=0)] = Field(0.6, description="D gain on motor velocity [N·m·s/rad].")


class Sensor(_Model):
    window_min: Annotated[Length, Field(ge=0)] = Field(0.004, description="Nearest distance the IR sensor reports.")
    window_max: PositiveLength = Field(0.011, description="Farthest distance the IR sensor reports (paper: 11 mm).")
    sponge_thickness: Annotated[Length, Field(ge=0)] = Field(0.007, description="Sponge on the wall (paper: 7 mm).")
    height: Annotated[Length, Field(ge=0)] = Field(0.006, description="Height of the sensor above the blade [m].")

    @model_validator(mode="after")
    def _window(self) -> Sensor:
        if self.window_min >= self.window_max:
            raise ValueError("window_min must be below window_max")
        return self


class Finger(_Model):
    geometry: FiveBar = Field(default_factory=FiveBar, description="Five-bar link lengths and fingertip shape.")
    alpha_limits: tuple[Angle, Angle] = Field(
        (math.radians(-30), math.radians(70)), description="Commandable angle of attack α [rad], (min, max)."
    )
    delta_limits: tuple[Angle, Angle] = Field(
        (math.radians(10), math.radians(120)),
        description="Commandable link angle δ [rad], kept away from the parallelogram's singularity at 0.",
    )
    delta_i: Angle = Field(math.radians(83), description="δ at the start of the approach (paper: 83°).")
    delta_s: Angle = Field(math.radians(25), description="δ of the extended scoop configuration (paper: 25°).")
    delta_f: Angle = Field(math.radians(25), description="δ of the flick's final configuration (paper: 25°).")
    alpha_i_range: tuple[Angle, Angle] = Field(
        (math.radians(20), math.radians(40)), description="Range of the initial angle of attack α_i (paper: 20–40°)."
    )
    alpha_f_range: tuple[Angle, Angle] = Field(
        (math.radians(-10), math.radians(5)), description="Range of the final angle of attack α_f (paper: −10–5°)."
    )
    gains: Gains = Field(default_factory=Gains, description="PD gain schedule per motor.")
    torque_limit: Annotated[Torque, Field(gt=0)] = Field(0.4, description="Motor torque limit [N·m] (Kt·I_max).")
    rotor_inertia: Annotated[Inertia, Field(ge=0)] = Field(5e-5, description="Rotor inertia per motor [kg·m²].")
    sensor: Sensor = Field(default_factory=Sensor, description="IR proximity sensor in the fingertip's wall.")

    @field_validator("alpha_limits", "delta_limits", "alpha_i_range", "alpha_f_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"(min, max) must be ordered, got ({math.degrees(v[0]):.1f}°, {math.degrees(v[1]):.1f}°)")
        return v

    def commandable(self, alpha_i: float, alpha_f: float) -> tuple[float, float]:
        """(α_i, α_f) clipped into the commandable box ``alpha_i_range`` × ``alpha_f_range`` [rad]."""
        (lo, hi), (lo_f, hi_f) = self.alpha_i_range, self.alpha_f_range
        return min(max(alpha_i, lo), hi), min(max(alpha_f, lo_f), hi_f)


class Contact(_Model):
    table_friction: Annotated[float, Field(gt=0)] = Field(0.35, description="Object–table Coulomb friction.")
    finger_friction: Annotated[float, Field(gt=0)] = Field(0.6, description="Object–fingertip Coulomb friction.")
    restitution: Annotated[float, Field(ge=0, le=1)] = Field(0.0, description="Restitution of every contact.")
    corner_friction: Annotated[float, Field(gt=0)] | None = Field(
        None,
        description="Effective friction μ at the scoop corner C for the Eq. (1) pre-check (tan α* = 1/μ); the blade's "
        "edge meets the object where it also bears on the table, so this is a calibrated coefficient, not a material "
        "value. Default: finger_friction.",
    )

    @property
    def scoop_corner_friction(self) -> float:
        return self.corner_friction if self.corner_friction is not None else self.finger_friction


class ObjectSpec(_Model):
    shape: Literal["disc", "box"] = Field(description="A disc (diameter) or a box (length × width).")
    diameter: Annotated[Length, Field(gt=0)] | None = Field(None, description="Disc diameter [m].")
    length: Annotated[Length, Field(gt=0)] | None = Field(None, description="Box length along x [m].")
    width: Annotated[Length, Field(gt=0)] | None = Field(None, description="Box width along y [m].")
    thickness: PositiveLength = Field(description="Thickness [m].")
    chamfer: Annotated[Length, Field(ge=0)] = Field(0.0, description="Chamfer on the bottom and top edges [m].")
    mass: Annotated[Mass, Field(gt=0)] = Field(description="Mass [kg].")
    com_offset: tuple[Length, Length] = Field(
        (0.0, 0.0), description="Centre-of-mass offset from the geometric centre in the object's plane (x, y) [m]."
    )
    drag_coefficient: Annotated[float, Field(ge=0)] = Field(
        1.17, description="Drag coefficient of the broad face; the frontal area follows from shape and attitude."
    )
    trained: bool = Field(False, description="Whether the object is one of the calibration (training) objects.")
    description: str = Field("", description="What the object is (paper reference).")

    @model_validator(mode="after")
    def _shape_fields(self) -> ObjectSpec:
        if self.shape == "disc":
            if self.diameter is None:
                raise ValueError("a disc needs a diameter")
            if self.length is not None or self.width is not None:
                raise ValueError("a disc takes diameter, not length/width")
        else:
            if self.length is None or self.width is None:
                raise ValueError("a box needs length and width")
            if self.diameter is not None:
                raise ValueError("a box takes length and width, not diameter")
        if 2 * self.chamfer >= self.thickness:
            raise ValueError(f"chamfer {self.chamfer * 1e3:.1f} mm is too large for thickness {self.thickness * 1e3:.1f} mm")
        if max(abs(self.com_offset[0]), abs(self.com_offset[1])) >= self.footprint_length / 2:
            raise ValueError("com_offset lies outside the object")
        return self

    @property
    def footprint_length(self) -> float:
        """Extent along x of the object lying in its catalog orientation [m]."""
        return float(self.diameter if self.shape == "disc" else self.length)  # type: ignore[arg-type]

    @property
    def footprint_width(self) -> float:
        return float(self.diameter if self.shape == "disc" else self.width)  # type: ignore[arg-type]

    @property
    def face_area(self) -> float:
        if self.shape == "disc":
            return math.pi * self.diameter**2 / 4  # type: ignore[operator]
        return self.length * self.width  # type: ignore[operator]

    @property
    def half_size(self) -> float:
        """Bounding radius of the object (for bar clearance with an unknown attitude) [m]."""
        return 0.5 * math.hypot(self.footprint_length, self.thickness) if self.shape == "disc" else 0.5 * math.sqrt(
            self.footprint_length**2 + self.footprint_width**2 + self.thickness**2
        )


class Planner(_Model):
    bar_clearance_margin: Annotated[Length, Field(ge=0)] = Field(
        0.10, description="Target apex above the bar's top when planning for a bucket [m]."
    )
    range_rule: Literal["equal_height", "fixed", "ratio"] = Field(
        "equal_height",
        description="Stationary target range: equal to the target height (paper), fixed_range, or range_ratio × height.",
    )
    fixed_range: Annotated[Length, Field(gt=0)] | None = Field(None, description="Stationary range for 'fixed'.")
    range_ratio: Annotated[float, Field(gt=0)] | None = Field(None, description="Range / height for 'ratio'.")
    model: str | None = Field(
        None, description="Path of the learned finger model (planner step 1), relative to the profile's folder."
    )

    @model_validator(mode="after")
    def _rule(self) -> Planner:
        if self.range_rule == "fixed" and self.fixed_range is None:
            raise ValueError("range_rule 'fixed' needs fixed_range")
        if self.range_rule == "ratio" and self.range_ratio is None:
            raise ValueError("range_rule 'ratio' needs range_ratio")
        return self


class Profile(_Model):
    name: str = Field(min_length=1, description="Name of the cell; calibration data lives in calibration/<name>/.")
    cell: Cell = Field(description="Table, bar and buckets in the flick frame.")
    arm: Arm = Field(description="Arm limits and the horizontal motion profile.")
    finger: Finger = Field(default_factory=Finger, description="The two-DOF five-bar finger.")
    contact: Contact = Field(default_factory=Contact, description="Contact properties of the plant.")
    objects: dict[str, ObjectSpec] = Field(min_length=1, description="Object catalog, by name.")
    planner: Planner = Field(default_factory=Planner, description="Planner settings.")

    def object(self, name: str) -> ObjectSpec:
        try:
            return self.objects[name]
        except KeyError:
            raise ProfileError(
                f"unknown object {name!r}; the catalog has {', '.join(sorted(self.objects))}", field="objects"
            ) from None

    def content_hash(self) -> str:
        """sha256 of the profile's SI content (formatting, comments and unit spelling do not change it)."""
        blob = json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()


class LoadedProfile(BaseModel):
    """A validated profile together with where it came from."""

    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    profile: Profile
    path: Path
    #: the mass calibration file applied over the catalog's masses (``flickctl calibrate mass --write``), if any
    masses_file: Path | None = None
    #: object -> calibrated mass [kg] taken from it
    calibrated_masses: dict[str, float] = {}
    #: content hash of the profile before the mass calibration (what a finger model is trained for: the learned
    #: map takes the mass as an input, so weighing an object does not invalidate it)
    base_hash: str | None = None
    #: the simulated world: the catalog's own masses (plus any object the mass calibration added), whatever the
    #: planner believes they weigh
    world_profile: Profile | None = None
    #: objects the mass calibration file added to the catalog (weighed with their shape given)
    added_objects: tuple[str, ...] = ()

    @property
    def masses_path(self) -> Path:
        """Where calibrated masses of this profile's objects live: ``masses.yaml`` beside the finger model (else in
        ``calibration/<profile name>/`` next to the profiles folder). ``load_profile`` reads it."""
        m = self.profile.planner.model
        base = (self.path.parent / m).parent if m else self.path.parent.parent / "calibration" / self.profile.name
        return base / MASSES_FILE

    @property
    def world(self) -> Profile:
        """The profile a simulated cell is built from (see ``world_profile``)."""
        return self.world_profile or self.profile

    @property
    def hash(self) -> str:
        return self.profile.content_hash()

    @property
    def model_key(self) -> str:
        """The hash a finger model must carry to be used with this profile."""
        return self.base_hash or self.hash


def _format_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif str(part).startswith(("function-", "constrained-")) or part in ("float", "str", "int"):
            continue
        else:
            name = str(part)
            # a key with a newline or other control characters would break the one-line message: show it quoted
            out += ("." if out else "") + (name if name.isprintable() else repr(name))
    return out


def format_validation_error(err: ValidationError, file: str) -> ProfileError:
    first = err.errors()[0]
    field = _format_loc(tuple(first["loc"]))
    msg = first["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    more = len(err.errors()) - 1
    if more:
        msg += f" (and {more} more error{'s' if more > 1 else ''})"
    return ProfileError(msg, file=file, field=field or "(top level)")


def read_yaml(path: Path):
    """Parse a YAML file with comments kept (ruamel round-trip), raising ProfileError with line and column."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import MarkedYAMLError, YAMLError

    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError("file not found", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ProfileError(f"cannot read: {e}", file=str(path)) from None
    yaml = YAML(typ="rt")
    try:
        return yaml.load(text)
    except MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "YAML"
        raise ProfileError(f"malformed YAML: {e.problem or e.context}", file=str(path), field=where) from None
    except YAMLError as e:
        raise ProfileError(f"malformed YAML: {e}", file=str(path)) from None


def _plain(data):
    """ruamel's CommentedMap/Seq -> plain dict/list (pydantic wants mappings it knows)."""
    if isinstance(data, dict):
        return {str(k) if not isinstance(k, str) else k: _plain(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_plain(v) for v in data]
    return data


def parse_profile(data, file: str = "<profile>") -> Profile:
    if not isinstance(data, dict):
        raise ProfileError("a profile must be a YAML mapping at the top level", file=file)
    try:
        return Profile.model_validate(_plain(data))
    except ValidationError as e:
        raise format_validation_error(e, file) from None


def resolve_profile_path(path: str | os.PathLike | None) -> Path:
    """--profile, else profiles/lab.yaml in the current directory, else $FLICKCTL_PROFILE."""
    if path is not None:
        return Path(path)
    if DEFAULT_PROFILE.exists():
        return DEFAULT_PROFILE
    env = os.environ.get(PROFILE_ENV)
    if env:
        return Path(env)
    raise ProfileError(
        f"no profile given, no {DEFAULT_PROFILE} in the current directory and ${PROFILE_ENV} is not set",
        file=str(DEFAULT_PROFILE),
    )


def load_profile(path: str | os.PathLike | None = None, *, masses: bool = True) -> LoadedProfile:
    """Read and validate a profile; with ``masses``, apply its mass calibration file when there is one."""
    p = resolve_profile_path(path)
    data = read_yaml(p)
    profile = parse_profile(data, str(p))
    lp = LoadedProfile(profile=profile, path=p)
    if not masses:
        return lp
    mp = lp.masses_path
    if not mp.is_file():
        return lp
    calibrated, added = read_masses(mp, profile)
    objects = {k: (o.model_copy(update={"mass": calibrated[k]}) if k in calibrated else o)
               for k, o in profile.objects.items()}
    objects.update(added)
    world = profile.model_copy(update={"objects": {**profile.objects, **added}})
    return LoadedProfile(profile=profile.model_copy(update={"objects": objects}), path=p, masses_file=mp,
                         calibrated_masses=calibrated, base_hash=lp.hash, world_profile=world,
                         added_objects=tuple(added))


MASSES_FILE = "masses.yaml"
SHAPE_KEYS = ("shape", "diameter", "length", "width", "thickness", "chamfer")
RECORD_KEYS = ("mass", "uncertainty", "catalog_mass", "seed", "backend", "profile_hash")


def read_masses(path: Path, profile: Profile) -> tuple[dict[str, float], dict[str, ObjectSpec]]:
    """From a mass calibration file (``masses: {name: {mass: "24.1 g", ...}}``): object -> mass [kg], and the
    objects it adds to the catalog (an entry for a name the catalog lacks carries its shape)."""
    data = _plain(read_yaml(path))
    file = str(path)
    if data is None:
        return {}, {}
    if not isinstance(data, dict) or not isinstance(data.get("masses"), dict) or set(data) - {"masses"}:
        raise ProfileError("a mass calibration file holds one mapping, masses: {object: {mass: ...}}", file=file,
                           field="masses")
    out: dict[str, float] = {}
    added: dict[str, ObjectSpec] = {}
    for name, entry in data["masses"].items():
        where = f"masses.{name}"
        if not isinstance(entry, dict) or "mass" not in entry:
            raise ProfileError("each entry needs a mass", file=file, field=f"{where}.mass")
        unknown = set(entry) - set(SHAPE_KEYS) - set(RECORD_KEYS)
        if unknown:
            raise ProfileError(f"unknown key {sorted(unknown)[0]!r} (allowed: {', '.join(RECORD_KEYS + SHAPE_KEYS)})",
                               file=file, field=f"{where}.{sorted(unknown)[0]}")
        try:
            m = parse_quantity(entry["mass"], "mass")
        except ValueError as e:
            raise ProfileError(str(e), file=file, field=f"{where}.mass") from None
        if not m > 0:
            raise ProfileError("a mass must be positive", file=file, field=f"{where}.mass")
        if name in profile.objects:
            out[str(name)] = m
            continue
        if "shape" not in entry:
            raise ProfileError(f"unknown object {name!r}; the catalog has {', '.join(sorted(profile.objects))} (an "
                               "object the catalog lacks needs its shape here)", file=file, field=where)
        spec = {k: entry[k] for k in SHAPE_KEYS if k in entry}
        try:
            added[str(name)] = ObjectSpec.model_validate({**spec, "mass": m, "description": "weighed by the finger"})
        except ValidationError as e:
            err = format_validation_error(e, file)
            raise ProfileError(err.reason, file=file,
                               field=where if err.field == "(top level)" else f"{where}.{err.field}") from None
        out[str(name)] = m
    return out, added
