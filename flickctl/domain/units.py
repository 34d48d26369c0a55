"""Unit strings in profiles: "50 cm", "24 g", "20 deg", "1.0 m/s" -> SI floats.

Code works in SI only (m, kg, rad, s, N·m). YAML may carry either a plain number (taken as SI) or a string with a
number and a unit of the field's dimension. A unit of the wrong dimension ("24 m" for a mass) is an error that names
the unit and the dimension that was expected.

Angles are the exception: in a file (a profile, a campaign, a hardware file, a noise model) an angle must carry its
unit ("20 deg", "0.35 rad"), because a bare 20 is as likely degrees as radians. The loaders validate with
``FILE_CONTEXT``, which makes a bare angle an error; code that builds models from SI floats passes no context.

``within`` attaches a plausibility bound to a field: a value of the right dimension but the wrong scale ("thickness:
16", a 16 m disc, where 16 mm was meant) is an error naming the bound and its physical reason.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any

from pydantic import AfterValidator, BeforeValidator, PlainSerializer, ValidationInfo

# dimension -> {unit spelling: factor to SI}
_UNITS: dict[str, dict[str, float]] = {
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "km": 1e3, "in": 0.0254},
    "mass": {"kg": 1.0, "g": 1e-3, "mg": 1e-6},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0, "°": math.pi / 180.0, "mrad": 1e-3},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0},
    "speed": {"m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3},
    "acceleration": {"m/s^2": 1.0, "m/s²": 1.0, "m/s2": 1.0, "g0": 9.80665},
    "angular_speed": {"rad/s": 1.0, "deg/s": math.pi / 180.0, "rpm": 2 * math.pi / 60.0},
    "torque": {"Nm": 1.0, "N m": 1.0, "N·m": 1.0, "mNm": 1e-3},
    "stiffness": {"Nm/rad": 1.0, "N m/rad": 1.0, "N·m/rad": 1.0},
    "damping": {"Nm s/rad": 1.0, "N m s/rad": 1.0, "N·m·s/rad": 1.0, "Nms/rad": 1.0},
    "inertia": {"kg m^2": 1.0, "kg·m²": 1.0, "kg m2": 1.0, "g cm^2": 1e-7, "g·cm²": 1e-7},
    "density": {"kg/m^3": 1.0, "kg/m³": 1.0, "g/cm^3": 1e3},
    "frequency": {"Hz": 1.0, "kHz": 1e3},
    "dimensionless": {"": 1.0, "%": 1e-2},
}

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_QUANTITY = re.compile(rf"^\s*(?P<num>{_NUMBER})\s*(?P<unit>.*?)\s*$")


def _normalise_unit(unit: str) -> str:
    return re.sub(r"\s+", " ", unit.strip())


def _lookup(unit: str) -> tuple[str, float] | None:
    for dim, table in _UNITS.items():
        if unit in table:
            return dim, table[unit]
    return None


def accepted_units(dimension: str) -> str:
    """The spellings a ``dimension`` takes, for messages: "'rad', 'deg', '°', 'mrad'"."""
    return ", ".join(repr(u) for u in _UNITS[dimension] if u)


def _bare_number_error(value: object, dimension: str) -> ValueError:
    return ValueError(
        f"a bare number ({value!r}) is ambiguous for an {dimension}: write its unit, one of "
        f"{accepted_units(dimension)} (for example {_example(dimension)!r})"
    )


def parse_quantity(value: object, dimension: str, *, require_unit: bool = False) -> float:
    """Return ``value`` in SI units of ``dimension``.

    ``value`` is a number (already SI) or a string ``"<number> <unit>"``; a bare numeric string is SI too, unless
    ``require_unit``, when a number without a unit is an error that lists the accepted units.
    Raises ``ValueError`` with a message fit for a user when the string is malformed or the unit belongs to another
    dimension.
    """
    if dimension not in _UNITS:
        raise KeyError(f"unknown dimension {dimension!r}")
    if require_unit and isinstance(value, (int, float)) and not isinstance(value, bool):
        raise _bare_number_error(value, dimension)
    if isinstance(value, bool):
        raise ValueError(f"expected a {dimension} (a number or a string like {_example(dimension)!r}), got {value!r}")
    if isinstance(value, (int, float)):
        try:
            result = float(value)
        except OverflowError:
            raise ValueError(f"{value!r} is too large for a {dimension}") from None
    elif isinstance(value, str):
        m = _QUANTITY.match(value)
        if not m:
            raise ValueError(f"{value!r} is not a number with a unit (for example {_example(dimension)!r})")
        unit = _normalise_unit(m.group("unit"))
        table = _UNITS[dimension]
        if unit == "" and require_unit:
            raise _bare_number_error(value.strip(), dimension)
        if unit == "" and dimension != "dimensionless":
            factor = 1.0
        elif unit in table:
            factor = table[unit]
        else:
            found = _lookup(unit)
            if found is not None:
                raise ValueError(
                    f"{value!r} has a unit of {found[0]} ({unit!r}); this field is a {dimension}, "
                    f"use one of {', '.join(repr(u) for u in table if u)}"
                )
            raise ValueError(
                f"unknown unit {unit!r} in {value!r}; a {dimension} takes one of "
                f"{', '.join(repr(u) for u in table if u)}"
            )
        try:
            result = float(m.group("num")) * factor
        except OverflowError:
            raise ValueError(f"{value!r} is too large for a {dimension}") from None
    else:
        raise ValueError(f"expected a {dimension} (a number or a string like {_example(dimension)!r}), got {value!r}")
    if not math.isfinite(result):
        raise ValueError(f"{value!r} is not a finite number")
    return result


def _example(dimension: str) -> str:
    examples = {
        "length": "50 cm",
        "mass": "24 g",
        "angle": "20 deg",
        "speed": "1.0 m/s",
        "time": "0.2 s",
        "acceleration": "5 m/s^2",
        "torque": "0.4 Nm",
        "stiffness": "12 Nm/rad",
        "damping": "0.6 Nm s/rad",
        "inertia": "3e-5 kg m^2",
    }
    return examples.get(dimension, "1.0")


#: validation context of data read from a file: angles must carry their unit there (see the module docstring)
FILE_CONTEXT: dict[str, Any] = {"source": "file"}

#: dimensions whose bare numbers a file may not use
_UNIT_REQUIRED_IN_FILES = frozenset({"angle"})


def _from_file(info: ValidationInfo | None) -> bool:
    ctx = getattr(info, "context", None)
    return isinstance(ctx, dict) and ctx.get("source") == FILE_CONTEXT["source"]


def _quantity(dimension: str):
    strict = dimension in _UNIT_REQUIRED_IN_FILES

    def parse(v: object, info: ValidationInfo) -> float:
        return parse_quantity(v, dimension, require_unit=strict and _from_file(info))

    return Annotated[
        float,
        BeforeValidator(parse),
        PlainSerializer(lambda v: float(v), return_type=float),
    ]


#: the unit a bound of each dimension is shown in, and the SI unit a bare number is read as
_SHOW = {"length": "m", "mass": "kg", "angle": "deg", "time": "s", "speed": "m/s", "acceleration": "m/s^2",
         "angular_speed": "rad/s", "torque": "Nm", "stiffness": "Nm/rad", "damping": "Nm s/rad",
         "inertia": "kg m^2", "density": "kg/m^3", "frequency": "Hz", "dimensionless": ""}


def _show(value: float, dimension: str, unit: str | None = None) -> str:
    unit = unit if unit is not None else _SHOW[dimension]
    return f"{value / _UNITS[dimension][unit]:.4g}" + (f" {unit}" if unit else "")


def within(dimension: str, lo: float | None = None, hi: float | None = None, *, why: str, unit: str | None = None,
           lo_open: bool = False, hi_open: bool = False) -> AfterValidator:
    """A plausibility bound [lo, hi] (SI) on a field of ``dimension``, with its physical reason ``why``.

    The error names the value, the bound (in ``unit``, default the dimension's usual one) and the reason; for a
    dimension whose bare numbers are SI it says so, since a bare number in the wrong unit is the usual cause.
    """
    if dimension not in _UNITS:
        raise KeyError(f"unknown dimension {dimension!r}")

    def check(v: float) -> float:
        below = lo is not None and (v <= lo if lo_open else v < lo)
        above = hi is not None and (v >= hi if hi_open else v > hi)
        if below or above:
            side = ("above" if above else "below") + (" or at" if (above and hi_open) or (below and lo_open) else "")
            bound = hi if above else lo
            name = "maximum" if above else "minimum"
            si = ("" if dimension in _UNIT_REQUIRED_IN_FILES or dimension == "dimensionless"
                  else f"; a bare number is read as {_SHOW[dimension]}")
            raise ValueError(
                f"{_show(v, dimension)} is {side} the plausible {name} of {_show(bound, dimension, unit)} "  # type: ignore[arg-type]
                f"({why}){si}"
            )
        return v

    return AfterValidator(check)


Length = _quantity("length")
Mass = _quantity("mass")
Angle = _quantity("angle")
Time = _quantity("time")
Speed = _quantity("speed")
Acceleration = _quantity("acceleration")
AngularSpeed = _quantity("angular_speed")
Torque = _quantity("torque")
Stiffness = _quantity("stiffness")
Damping = _quantity("damping")
Inertia = _quantity("inertia")
Density = _quantity("density")
Frequency = _quantity("frequency")
Ratio = _quantity("dimensionless")
