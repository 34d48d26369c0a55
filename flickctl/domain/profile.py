"""Cell profiles: pydantic v2 models of a scoop-and-flick cell, loaded from YAML.

Every field is SI inside the code. YAML may give a plain number (SI) or a unit string ("50 cm", "24 g"); an angle
must carry its unit ("20 deg", "0.35 rad"): a bare angle in a file is an error. Every quantity has a plausibility
bound, written next to it with its physical reason, so a value in the wrong unit ("thickness: 16" for 16 mm) is an
error that names the field and the bound instead of a 16 m disc. All models forbid unknown keys, so a typo is an
error that names the field (with the nearest valid key) rather than a silently ignored setting.

Frames: the *flick frame* has its origin on the table surface at the flick point, x toward the buckets, z up,
y completing a right-handed frame. The *finger frame* has its origin on the motors' common axis (the TCP), with the
same axes as the flick frame.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import types
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..errors import ProfileError
from ..support.yamlfile import plain, read_yaml
from .units import (
    FILE_CONTEXT,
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
    parse_quantity,
    within,
)

DEFAULT_PROFILE = Path("profiles") / "lab.yaml"
PROFILE_ENV = "FLICKCTL_PROFILE"

PositiveLength = Annotated[Length, Field(gt=0)]
M = TypeVar("M", bound=BaseModel)

# --- plausibility bounds shared with the campaign and the planner (SI) ------------------------------------------------
#: a bar, or a target apex: a table-top cell under a lab ceiling; the calibrated flicks reach below 1 m
BAR_HEIGHT_MAX = 3.0
#: how far a bucket (or a target range) may lie: a table-top cell is a few metres long; a 1 m/s arm adds under 1 m
#: to the ~1 m a flick flies
RANGE_MAX = 5.0
#: heaviest object: the paper's objects weigh 14-43 g and the 0.475 N·m motors at a ~7 cm lever lift ~0.7 kg at most
OBJECT_MASS_MAX = 1.0
#: fastest arm: ur_rtde refuses tool speeds above 3.0 m/s (UR_TOOL_VELOCITY_MAX, see hardware/arm.py) and no
#: collaborative arm's tool goes past ~5 m/s; a larger number is cm/s or mm/s written as m/s
ARM_SPEED_MAX = 5.0
#: an angle of attack beyond ±90° points the blade backwards, away from the object it should slide under
ALPHA_MAX_DEG = 90.0


def _len_max(hi: float, why: str, unit: str = "m"):
    return within("length", hi=hi, unit=unit, why=why)


def _angle_in(lo_deg: float, hi_deg: float, why: str, *, open_: bool = False):
    return within("angle", math.radians(lo_deg), math.radians(hi_deg), why=why, lo_open=open_, hi_open=open_)


FingerLink = Annotated[PositiveLength, _len_max(0.3, "a finger link: the paper's are 35-50 mm; above 30 cm is a length "
                                                     "in mm written as m", "cm")]
AttackAngle = Annotated[Angle, _angle_in(-ALPHA_MAX_DEG, ALPHA_MAX_DEG, "beyond ±90° the blade points backwards")]
LinkAngle = Annotated[Angle, _angle_in(0.0, 180.0, "δ is the angle between the distal link and the proximal link: "
                                                   "0° and 180° are the parallelogram's singular, folded poses",
                                       open_=True)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class Bar(_Model):
    x: Annotated[PositiveLength, _len_max(RANGE_MAX, "a table-top cell is a few metres long")] = Field(
        description="Distance of the bar's centre line from the flick point along x [m].")
    height: Annotated[PositiveLength, _len_max(BAR_HEIGHT_MAX, "a table-top cell under a lab ceiling; the flicks "
                                                               "reach below 1 m")] = Field(
        description="Height of the bar's top above the table [m] (paper: 0.50 m).")
    thickness: Annotated[PositiveLength, _len_max(0.5, "a bar, not a wall", "cm")] = Field(
        0.02, description="Thickness of the bar along x [m].")


class Bucket(_Model):
    name: str = Field(min_length=1, description="Name used on the command line (--bucket NAME).")
    range: Annotated[PositiveLength, _len_max(RANGE_MAX, "a table-top cell: a flick flies ~1 m, the arm adds under "
                                                         "1 m")] = Field(
        description="Distance of the bucket's centre from the flick point along x [m].")
    opening_diameter: Annotated[PositiveLength, _len_max(1.0, "a bucket or tray on a table, not a pool")] = Field(
        description="Inner diameter of the bucket's opening [m].")
    rim_height: Annotated[Length, Field(ge=0), _len_max(1.0, "a bucket standing on the table")] = Field(
        description="Height of the rim above the table [m].")


class Layout(_Model):
    """The cell's layout on the table: the bar and the buckets in the flick frame (the profile's ``cell:`` block).

    "Cell" means three things in flickctl; each has its own name in the code: the *robot cell* (the arm, the finger,
    the table: a profile and a calibration folder of its own, ``flickctl cell new``, :mod:`flickctl.services.cells`,
    :mod:`flickctl.hardware.cell`), its *layout* (this class), and a *table cell* of a campaign (an object × target
    and its trials, :class:`flickctl.services.campaign.TableCell`)."""

    bar: Bar = Field(description="The horizontal bar the object must clear.")
    buckets: list[Bucket] = Field(min_length=1, description="Target buckets, beyond the bar.")

    @model_validator(mode="after")
    def _buckets_beyond_bar(self) -> Layout:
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
    max_speed: Annotated[Speed, Field(gt=0), within("speed", hi=ARM_SPEED_MAX, why="a table-top arm's tool speed: "
                                                        "ur_rtde refuses above 3.0 m/s")] = Field(
        description="Largest horizontal TCP speed the arm may command.")
    max_acceleration: Annotated[Acceleration, Field(gt=0), within(
        "acceleration", hi=150.0, why="ur_rtde's tool acceleration limit (UR_TOOL_ACCELERATION_MAX)")] = Field(
        description="Horizontal TCP acceleration limit.")
    follow_through: Annotated[Time, Field(ge=0), within(
        "time", hi=1.0, why="paper: 0.2 s; a second at the arm's speed carries the TCP over a metre past the flick "
        "point, out of a table-top workspace")] = Field(
        0.2, description="Time the arm holds its speed after the flick command before decelerating (paper: 0.2 s)."
    )
    approach_speed: Annotated[Speed, Field(gt=0), within("speed", hi=ARM_SPEED_MAX, why="a table-top arm's tool "
                                                         "speed")] = Field(
        0.3, description="Horizontal speed at which the fingertip slides into the object (the scoop)."
    )
    object_offset: Annotated[PositiveLength, _len_max(1.0, "the object starts on the table within the arm's reach of "
                                                           "the flick point")] = Field(
        0.12, description="Distance along x from the object's near edge to the flick point at the start of a throw."
    )
    start_gap: Annotated[PositiveLength, _len_max(0.5, "the approach starts next to the object", "cm")] = Field(
        0.03, description="Distance along x from the fingertip edge to the object's near edge at the start."
    )

    @model_validator(mode="after")
    def _approach_within_limit(self) -> Arm:
        if self.approach_speed > self.max_speed:
            raise ValueError(f"approach_speed {self.approach_speed:.3f} m/s exceeds max_speed {self.max_speed:.3f} m/s "
                             "(the same arm)")
        return self


#: the paper's links weigh 20-30 g; 0.5 kg at a 10 cm lever is already 0.49 N·m, all a ~0.5 N·m motor gives
_LINK_WHY = "a 0.5 kg link at 10 cm already takes the motor's whole ~0.5 N·m to hold up"


class FiveBar(_Model):
    """A parallelogram five-bar: both motors on one axis (the TCP).

    Motor 1 drives the proximal link (length ``proximal``) at absolute angle θ1. Motor 2 drives a crank at absolute
    angle θ2; the coupler and the distal link close the parallelogram, so the distal link is parallel to the crank
    and its absolute angle is θ2 whatever the crank's length (which is why the profile has none: see
    ``REMOVED_FIELDS``). The distal link carries the L-shaped fingertip, its wall at a right angle to the blade.
    """

    # defaults of angles are unit strings: file data is validated with its defaults, and a bare angle is an error there
    proximal: FingerLink = Field(0.05, description="Proximal link, motor-1 axis to the elbow [m].")
    distal: FingerLink = Field(0.05, description="Elbow to the fingertip's inner corner along the distal link [m].")
    blade_length: FingerLink = Field(0.05, description="Inner corner to the blade's leading edge [m].")
    blade_angle: Annotated[Angle, _angle_in(-90.0, 90.0, "the blade continues the distal link forward; past ±90° it "
                                                         "would fold back along it")] = Field(
        "-10 deg", description="Angle β from the distal link's direction to the blade's direction [rad]."
    )
    blade_thickness: Annotated[PositiveLength, _len_max(0.02, "a blade that slides under objects 8-16 mm thick",
                                                        "mm")] = Field(
        0.0035, description="Blade thickness including its collision margin [m].")
    width: FingerLink = Field(0.05, description="Fingertip width along y [m].")
    wall_height: Annotated[PositiveLength, _len_max(0.1, "the fingertip's wall holds objects up to 10 cm thick",
                                                    "cm")] = Field(
        0.02, description="Height of the fingertip's inner wall above the blade [m].")
    link_mass: Annotated[Mass, Field(gt=0), within("mass", hi=0.5, unit="g", why=_LINK_WHY)] = Field(
        0.02, description="Mass of the proximal link [kg].")
    distal_mass: Annotated[Mass, Field(gt=0), within("mass", hi=0.5, unit="g", why=_LINK_WHY)] = Field(
        0.03, description="Mass of the distal link with fingertip [kg].")


#: at 1000 N·m/rad a 0.03° error already saturates a 0.5 N·m finger motor: a larger P gain does nothing but ring
_P_MAX = within("stiffness", hi=1000.0, why="a 0.03° error would saturate a 0.5 N·m motor")
#: at 10 N·m·s/rad a 0.05 rad/s motion already saturates a 0.5 N·m motor
_D_MAX = within("damping", hi=10.0, why="a 0.05 rad/s motion would saturate a 0.5 N·m motor")


class Gains(_Model):
    p_low: Annotated[Stiffness, Field(gt=0), _P_MAX] = Field(12.0, description="P gain before (α_s, δ_s) [N·m/rad].")
    p_high: Annotated[Stiffness, Field(gt=0), _P_MAX] = Field(48.0, description="P gain past (α_s, δ_s) [N·m/rad].")
    d: Annotated[Damping, Field(ge=0), _D_MAX] = Field(0.6, description="D gain on motor velocity [N·m·s/rad].")


#: an IR proximity sensor in the fingertip's wall sees the object across the blade: the paper's reads 4-11 mm
_IR_MAX = within("length", hi=0.2, unit="mm", why="a proximity sensor in the fingertip's wall (paper: 4-11 mm)")


class Sensor(_Model):
    window_min: Annotated[Length, Field(ge=0), _IR_MAX] = Field(
        0.004, description="Nearest distance the IR sensor reports.")
    window_max: Annotated[PositiveLength, _IR_MAX] = Field(
        0.011, description="Farthest distance the IR sensor reports (paper: 11 mm).")
    sponge_thickness: Annotated[Length, Field(ge=0), _len_max(0.05, "a sponge pad on the fingertip's wall",
                                                              "mm")] = Field(
        0.007, description="Sponge on the wall (paper: 7 mm).")
    height: Annotated[Length, Field(ge=0), _len_max(0.1, "the sensor sits in the fingertip's wall", "mm")] = Field(
        0.006, description="Height of the sensor above the blade [m].")

    @model_validator(mode="after")
    def _window(self) -> Sensor:
        if self.window_min >= self.window_max:
            raise ValueError("window_min must be below window_max")
        return self


class Finger(_Model):
    geometry: FiveBar = Field(default_factory=FiveBar, description="Five-bar link lengths and fingertip shape.")
    # defaults of angles are unit strings (see FiveBar); the same values as math.radians of the numbers, to the bit
    alpha_limits: tuple[AttackAngle, AttackAngle] = Field(
        ("-30 deg", "70 deg"), description="Commandable angle of attack α [rad], (min, max)."
    )
    delta_limits: tuple[LinkAngle, LinkAngle] = Field(
        ("10 deg", "120 deg"),
        description="Commandable link angle δ [rad], kept away from the parallelogram's singularity at 0.",
    )
    delta_i: LinkAngle = Field("83 deg", description="δ at the start of the approach (paper: 83°).")
    delta_s: LinkAngle = Field("25 deg", description="δ of the extended scoop configuration (paper: 25°).")
    delta_f: LinkAngle = Field("25 deg", description="δ of the flick's final configuration (paper: 25°).")
    alpha_i_range: tuple[AttackAngle, AttackAngle] = Field(
        ("20 deg", "40 deg"), description="Range of the initial angle of attack α_i (paper: 20–40°)."
    )
    alpha_f_range: tuple[AttackAngle, AttackAngle] = Field(
        ("-10 deg", "5 deg"), description="Range of the final angle of attack α_f (paper: −10–5°)."
    )
    gains: Gains = Field(default_factory=Gains, description="PD gain schedule per motor.")
    torque_limit: Annotated[Torque, Field(gt=0), within(
        "torque", hi=10.0, why="a gimbal-class finger motor gives 0.1-1 N·m; 10 N·m is a geared arm joint")] = Field(
        0.4, description="Motor torque limit [N·m] (Kt·I_max).")
    rotor_inertia: Annotated[Inertia, Field(ge=0), within(
        "inertia", hi=1e-2, why="a finger motor's rotor: 1e-2 kg·m² is a 1 kg ring of 10 cm radius")] = Field(
        5e-5, description="Rotor inertia per motor [kg·m²].")
    sensor: Sensor = Field(default_factory=Sensor, description="IR proximity sensor in the fingertip's wall.")

    @field_validator("alpha_limits", "delta_limits", "alpha_i_range", "alpha_f_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"(min, max) must be ordered, got ({math.degrees(v[0]):.1f}°, {math.degrees(v[1]):.1f}°)")
        return v

    @model_validator(mode="after")
    def _within_limits(self) -> Finger:
        """The commanded ranges and configurations lie inside what the finger can be commanded to (its limits)."""
        def deg(v: float) -> str:
            return f"{math.degrees(v):.1f}°"

        lo, hi = self.alpha_limits
        for name in ("alpha_i_range", "alpha_f_range"):
            r = getattr(self, name)
            if r[0] < lo - 1e-12 or r[1] > hi + 1e-12:
                raise ValueError(f"{name} ({deg(r[0])}, {deg(r[1])}) lies outside alpha_limits ({deg(lo)}, {deg(hi)}): "
                                 "the finger cannot be commanded there")
        lo, hi = self.delta_limits
        for name in ("delta_i", "delta_s", "delta_f"):
            v = getattr(self, name)
            if not lo - 1e-12 <= v <= hi + 1e-12:
                raise ValueError(f"{name} {deg(v)} lies outside delta_limits ({deg(lo)}, {deg(hi)}): the finger "
                                 "cannot be commanded there")
        if self.sensor.height > self.geometry.wall_height:
            raise ValueError(f"sensor.height {self.sensor.height * 1e3:.1f} mm is above the fingertip's wall "
                             f"(geometry.wall_height {self.geometry.wall_height * 1e3:.1f} mm) that holds it")
        return self

    def commandable(self, alpha_i: float, alpha_f: float) -> tuple[float, float]:
        """(α_i, α_f) clipped into the commandable box ``alpha_i_range`` × ``alpha_f_range`` [rad]."""
        (lo, hi), (lo_f, hi_f) = self.alpha_i_range, self.alpha_f_range
        return min(max(alpha_i, lo), hi), min(max(alpha_f, lo_f), hi_f)


#: dry contacts have μ below ~1.5 (rubber on a dry surface ~1-2): a μ above 3 is a percentage or a typo
_MU_MAX = within("dimensionless", hi=3.0, why="dry friction stays below ~2, even rubber")


class Contact(_Model):
    table_friction: Annotated[float, Field(gt=0), _MU_MAX] = Field(0.35, description="Object–table Coulomb friction.")
    finger_friction: Annotated[float, Field(gt=0), _MU_MAX] = Field(
        0.6, description="Object–fingertip Coulomb friction.")
    restitution: Annotated[float, Field(ge=0, le=1)] = Field(0.0, description="Restitution of every contact.")


#: the finger (a 7 cm blade, 5 cm wide) scoops objects of a few cm: wider than 50 cm is a length in mm written as m
_OBJECT_WIDTH_MAX = within("length", hi=0.5, unit="cm", why="an object a 5 cm fingertip scoops (paper: 70-118 mm)")
OBJECT_MASS_BOUND = within("mass", hi=OBJECT_MASS_MAX, unit="g", why="the paper's objects weigh 14-43 g; the "
                           "0.475 N·m motors at a ~7 cm lever hold at most ~0.7 kg")


class ObjectSpec(_Model):
    shape: Literal["disc", "box"] = Field(description="A disc (diameter) or a box (length × width).")
    diameter: Annotated[Length, Field(gt=0), _OBJECT_WIDTH_MAX] | None = Field(None, description="Disc diameter [m].")
    length: Annotated[Length, Field(gt=0), _OBJECT_WIDTH_MAX] | None = Field(
        None, description="Box length along x [m].")
    width: Annotated[Length, Field(gt=0), _OBJECT_WIDTH_MAX] | None = Field(None, description="Box width along y [m].")
    thickness: Annotated[PositiveLength, _len_max(0.10, "a thin object the blade slides under (paper: 8-16 mm)",
                                                  "cm")] = Field(description="Thickness [m].")
    chamfer: Annotated[Length, Field(ge=0)] = Field(0.0, description="Chamfer on the bottom and top edges [m].")
    mass: Annotated[Mass, Field(gt=0), OBJECT_MASS_BOUND] = Field(description="Mass [kg].")
    com_offset: tuple[Length, Length] = Field(
        (0.0, 0.0), description="Centre-of-mass offset from the geometric centre in the object's plane (x, y) [m]."
    )
    drag_coefficient: Annotated[float, Field(ge=0), within(
        "dimensionless", hi=3.0, why="bluff bodies have drag coefficients of 1-2.3 (a flat plate 1.17)")] = Field(
        1.17, description="Drag coefficient of the broad face; the frontal area follows from shape and attitude."
    )
    trained: bool = Field(False, description="Whether the object is one of the calibration (training) objects: "
                                           "`calibrate collect` flicks these, in the catalog's order.")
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
            raise ValueError(f"chamfer {self.chamfer * 1e3:.1f} mm is too large for thickness "
                             f"{self.thickness * 1e3:.1f} mm")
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
    bar_clearance_margin: Annotated[Length, Field(ge=0), _len_max(
        1.0, "the calibrated flicks reach below 1 m, so no margin above the bar can be 1 m", "cm")] = Field(
        0.10, description="Target apex above the bar's top when planning for a bucket [m]."
    )
    range_rule: Literal["equal_height", "fixed", "ratio"] = Field(
        "equal_height",
        description="Stationary target range: equal to the target height (paper), fixed_range, or range_ratio × "
                    "height.",
    )
    fixed_range: Annotated[Length, Field(gt=0), _len_max(RANGE_MAX, "a table-top cell")] | None = Field(
        None, description="Stationary range for 'fixed'.")
    range_ratio: Annotated[float, Field(gt=0), within(
        "dimensionless", hi=20.0, why="R/H = 4/tan θ for a launch at θ: 20 is a launch under 12°, flatter than a flick "
        "over a bar")] | None = Field(None, description="Range / height for 'ratio'.")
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
    cell: Layout = Field(description="The layout: bar and buckets on the table, in the flick frame.")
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


# --- the flick key: what the calibration flicks depend on (issue 12) ------------------------------------------------
#: The calibration flicks are taken with the arm still at the flick point, on the open table (no bar, no buckets:
#: ``flickctl.services.calibration.collect``). What shapes them is the finger, the contact, the objects flicked and,
#: when the object is scooped onto the finger first, the arm's approach. Everything else (``name``, ``cell.*``,
#: ``planner.*``, the rest of the catalog, descriptions, ``trained:``, ``arm.max_speed`` and ``arm.follow_through``,
#: the commandable box) does not change a flick: tests/test_flick_key.py shows it with
#: seeded A/B flicks in the plant. The commandable box (``finger.alpha_i_range``/``alpha_f_range``) chooses which
#: commands a collection draws, not what a command does; the model stores it and the planner warns outside it.
FLICK_FINGER_UNKEYED = ("alpha_i_range", "alpha_f_range")
FLICK_CONTACT_FIELDS = ("table_friction", "finger_friction", "restitution")
#: the approach of a scooped calibration flick: the fingertip's speed into the object, where it starts, how fast the
#: arm speeds up and brakes, and how far it carries the object to the flick point (the A/B shows object_offset moves
#: the apex by ~1 mm)
FLICK_ARM_FIELDS = ("approach_speed", "start_gap", "max_acceleration", "object_offset")
#: an object's physical description; the mass is a model input, the name, ``trained`` and ``description`` are labels
FLICK_OBJECT_FIELDS = ("shape", "diameter", "length", "width", "thickness", "chamfer", "com_offset",
                       "drag_coefficient")


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k in sorted(value):
            _flatten(f"{prefix}.{k}", value[k], out)
    else:
        out[prefix] = value


def flick_fields(profile: Profile, objects, *, scooped: bool) -> dict[str, Any]:
    """The profile's fields a calibration flick depends on, flat (``finger.torque_limit`` -> 0.475), SI, JSON values.

    ``objects``: the catalog names the flicks were taken with (an object the profile lacks is ``None``);
    ``scooped``: the objects came onto the finger by a scoop (then the arm's approach counts too)."""
    out: dict[str, Any] = {}
    finger = profile.finger.model_dump(mode="json")
    for k in FLICK_FINGER_UNKEYED:
        finger.pop(k)
    _flatten("finger", finger, out)
    contact = profile.contact.model_dump(mode="json")
    for k in FLICK_CONTACT_FIELDS:
        out[f"contact.{k}"] = contact[k]
    if scooped:
        arm = profile.arm.model_dump(mode="json")
        for k in FLICK_ARM_FIELDS:
            out[f"arm.{k}"] = arm[k]
    for name in sorted(set(objects)):
        o = profile.objects.get(name)
        if o is None:
            out[f"objects.{name}"] = None
            continue
        spec = o.model_dump(mode="json")
        for k in FLICK_OBJECT_FIELDS:
            out[f"objects.{name}.{k}"] = spec[k]
    return out


def fields_hash(fields: dict[str, Any]) -> str:
    """sha256 of a flat field record (sorted keys, canonical JSON): the flick key of ``flick_fields`` and the
    plant's fields together."""
    blob = json.dumps(fields, sort_keys=True, separators=(",", ":"), allow_nan=True)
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
    #: content hash of the profile before the mass calibration (the mass is a finger model input, and not in its
    #: flick key, so weighing an object does not invalidate a model)
    base_hash: str | None = None
    #: the simulated world: the catalog's own masses (plus any object the mass calibration added), whatever the
    #: planner believes they weigh
    world_profile: Profile | None = None
    #: objects the mass calibration file added to the catalog (weighed with their shape given)
    added_objects: tuple[str, ...] = ()

    @property
    def calibration_dir(self) -> Path:
        """The cell's own folder for what it writes (masses, flicks, a model of its own): ``calibration/<profile
        name>/`` beside the profiles folder (``profiles/lab.yaml`` -> ``calibration/lab/``). The finger model it plans
        with (``planner.model``) may live in another cell's folder while the flick key matches."""
        return self.path.parent.parent / "calibration" / self.profile.name

    @property
    def masses_path(self) -> Path:
        """Where calibrated masses of this profile's objects live: ``masses.yaml`` in the cell's own
        ``calibration_dir`` (never beside a finger model it shares with another cell). ``load_profile`` reads it."""
        return self.calibration_dir / MASSES_FILE

    @property
    def world(self) -> Profile:
        """The profile a simulated cell is built from (see ``world_profile``)."""
        return self.world_profile or self.profile

    @property
    def hash(self) -> str:
        return self.profile.content_hash()

    @property
    def model_key(self) -> str:
        """The profile's hash before the mass calibration (provenance of what was trained or weighed with it).
        Whether a finger model fits the profile is its flick key's business (``flick_fields``), not this hash."""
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


def _unwrap(tp: Any) -> Any:
    """The model class (or container type) behind an annotation: Annotated and Optional stripped."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin is Union or origin is types.UnionType:
            args = [a for a in get_args(tp) if a is not type(None)]
            if len(args) != 1:
                return tp
            tp = args[0]
        else:
            return tp


def _model_at(root: type[BaseModel] | None, loc: tuple) -> type[BaseModel] | None:
    """The model class whose field ``loc`` names (``loc`` minus its last part walked down from ``root``)."""
    tp: Any = root
    for part in loc:
        tp = _unwrap(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            f = tp.model_fields.get(str(part))
            if f is None:
                return None
            tp = f.annotation
        elif get_origin(tp) is dict:  # objects.<name>: the value type
            tp = get_args(tp)[1]
        elif get_origin(tp) in (list, tuple) and isinstance(part, int):  # cells[i], motors[i]: the item type
            args = get_args(tp)
            tp = args[part] if get_origin(tp) is tuple and Ellipsis not in args and part < len(args) else args[0]
        else:
            return None
    tp = _unwrap(tp)
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _by_title(title: str) -> type[BaseModel] | None:
    """The model class a ValidationError's title names (when the caller did not say), if exactly one has it."""
    found, todo = [], list(BaseModel.__subclasses__())
    while todo:
        c = todo.pop()
        todo.extend(c.__subclasses__())
        if c.__name__ == title:
            found.append(c)
    return found[0] if len(found) == 1 else None


def _reason(e: Any) -> str:
    msg = e["msg"]
    return msg[len("Value error, "):] if msg.startswith("Value error, ") else msg


def format_validation_error(err: ValidationError, file: str, model: type[BaseModel] | None = None) -> ProfileError:
    """One ProfileError for a ValidationError: the first unknown key if there is one (with the nearest valid key of
    its model, via difflib), else the first error; a missing field it hides is named in the same line."""
    errors = err.errors()
    root = model or _by_title(err.title)
    extra = [e for e in errors if e["type"] == "extra_forbidden"]
    first = extra[0] if extra else errors[0]
    field = _format_loc(tuple(first["loc"]))
    msg = _reason(first)
    if extra:
        key = str(first["loc"][-1]) if first["loc"] else ""
        owner = _model_at(root, tuple(first["loc"][:-1])) if root is not None else None
        if owner is not None:
            match = difflib.get_close_matches(key, list(owner.model_fields), n=1, cutoff=0.6)
            msg += f": unknown key {key!r}" + (f"; did you mean {match[0]!r}?" if match else
                                               f"; {owner.__name__} takes {', '.join(owner.model_fields)}")
        missing = [_format_loc(tuple(e["loc"])) for e in errors if e["type"] == "missing"]
        if missing:
            msg += f" (missing: {', '.join(missing)})"
    more = len(errors) - 1 - (len([e for e in errors if e["type"] == "missing"]) if extra else 0)
    if more:
        msg += f" (and {more} more error{'s' if more > 1 else ''})"
    return ProfileError(msg, file=file, field=field or "(top level)")


def validate_file(model: type[M], data: Any, file: str) -> M:
    """``model`` validated from the plain data of a file (``FILE_CONTEXT``: angles must carry their unit there),
    a ValidationError turned into one ProfileError naming the file and the field."""
    try:
        return model.model_validate(data, context=FILE_CONTEXT)
    except ValidationError as e:
        raise format_validation_error(e, file, model) from None


# --- fields a profile no longer has (issue 13: a field nothing reads goes) --------------------------------------------
#: field path -> why it went and what to do. Each was read by nothing: not the plant, the controller, the planner,
#: the hardware nor the rendering (a seeded A/B on the code before the removal changed all four at once and got the
#: same calibration flicks and planned throws, bit for bit: /work/notes/layers2-figures.md).
REMOVED_FIELDS: dict[tuple[str, ...], str] = {
    ("cell", "table_height"): "the flick frame's z = 0 is the table top and nothing depends on the floor's height "
                              "(not even the rendering); delete it",
    ("finger", "geometry", "crank"): "the parallelogram keeps the distal link parallel to motor 2's crank whatever "
                                     "the crank's length (the link that counts is finger.geometry.distal), and the "
                                     "light crank is not modelled as a body; delete it",
    ("finger", "geometry", "wall_angle"): "the fingertip's wall stands at a right angle to the blade, the paper's L, "
                                          "as the plant builds it; no other angle was ever modelled; delete it",
    ("contact", "corner_friction"): "Eq. (1)'s pre-check takes the blade's own friction, contact.finger_friction, "
                                    "not a value refitted to the plant; delete it",
}
#: the removed fields as a flick key records them (``flick_fields``: ``finger.geometry.crank``); a finger model
#: trained before their removal recorded their values, which never shaped a flick
REMOVED_KEYS = tuple(".".join(path) for path in REMOVED_FIELDS)


def removed_field(data: Any) -> tuple[str, str] | None:
    """(field, reason) of the first removed field ``data`` (a profile's plain data) still has, or None."""
    for path, why in REMOVED_FIELDS.items():
        node = data
        for key in path[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict) and path[-1] in node:
            return ".".join(path), why
    return None


def without_removed_fields(data: dict) -> dict:
    """A profile's plain data (a stored snapshot) without the removed fields: they never changed a trial, so a
    campaign stored before their removal resumes as it was planned (its profile hash changes, which resume says)."""
    out = json.loads(json.dumps(data))
    for path in REMOVED_FIELDS:
        node = out
        for key in path[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(path[-1], None)
    return out


def parse_profile(data, file: str = "<profile>") -> Profile:
    if not isinstance(data, dict):
        raise ProfileError("a profile must be a YAML mapping at the top level", file=file)
    gone = removed_field(plain(data))
    if gone is not None:
        raise ProfileError(f"removed field: {gone[1]}", file=file, field=gone[0])
    try:
        return Profile.model_validate(plain(data), context=FILE_CONTEXT)
    except ValidationError as e:
        raise format_validation_error(e, file, Profile) from None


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
    data = plain(read_yaml(path))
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
        try:
            OBJECT_MASS_BOUND.func(m)  # type: ignore[call-arg]  # the bound is a one-argument check (units.within)
        except ValueError as e:
            raise ProfileError(str(e), file=file, field=f"{where}.mass") from None
        if name in profile.objects:
            out[str(name)] = m
            continue
        if "shape" not in entry:
            raise ProfileError(f"unknown object {name!r}; the catalog has {', '.join(sorted(profile.objects))} (an "
                               "object the catalog lacks needs its shape here)", file=file, field=where)
        spec = {k: entry[k] for k in SHAPE_KEYS if k in entry}
        try:
            added[str(name)] = ObjectSpec.model_validate({**spec, "mass": m, "description": "weighed by the finger"},
                                                         context=FILE_CONTEXT)
        except ValidationError as e:
            err = format_validation_error(e, file, ObjectSpec)
            raise ProfileError(err.reason, file=file,
                               field=where if err.field == "(top level)" else f"{where}.{err.field}") from None
        out[str(name)] = m
    return out, added
