"""Unit strings -> SI floats (flickctl.domain.units)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import BaseModel, ValidationError

from flickctl.domain.units import _UNITS, Damping, Length, Mass, parse_quantity

# --- one accepted spelling per dimension --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "dimension", "si"),
    [
        ("50 cm", "length", 0.5),
        ("50cm", "length", 0.5),
        ("  12 mm ", "length", 0.012),
        ("1.5 m", "length", 1.5),
        ("2 in", "length", 0.0508),
        ("24 g", "mass", 0.024),
        ("0.024 kg", "mass", 0.024),
        ("20 deg", "angle", math.radians(20)),
        ("20 °", "angle", math.radians(20)),
        ("-10 deg", "angle", math.radians(-10)),
        ("0.5 rad", "angle", 0.5),
        ("0.2 s", "time", 0.2),
        ("200 ms", "time", 0.2),
        ("1.0 m/s", "speed", 1.0),
        ("30 cm/s", "speed", 0.3),
        ("4 m/s^2", "acceleration", 4.0),
        ("1 g0", "acceleration", 9.80665),
        ("60 rpm", "angular_speed", 2 * math.pi),
        ("0.4 Nm", "torque", 0.4),
        ("400 mNm", "torque", 0.4),
        ("12 Nm/rad", "stiffness", 12.0),
        ("0.6 Nm s/rad", "damping", 0.6),
        ("0.6 N m s/rad", "damping", 0.6),
        ("0.6  Nm   s/rad", "damping", 0.6),  # runs of spaces inside the unit are normalised
        ("3e-5 kg m^2", "inertia", 3e-5),
        ("1 g/cm^3", "density", 1000.0),
        ("1 kHz", "frequency", 1000.0),
        ("50 %", "dimensionless", 0.5),
        (".5 m", "length", 0.5),
        ("5. m", "length", 5.0),
        ("+1e-3 m", "length", 1e-3),
    ],
)
def test_unit_strings(text, dimension, si):
    assert parse_quantity(text, dimension) == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize("value", [0.5, 3, -2.25, 0, 1e-9])
@pytest.mark.parametrize("dimension", ["length", "mass", "angle", "speed", "damping"])
def test_plain_numbers_are_si(value, dimension):
    out = parse_quantity(value, dimension)
    assert isinstance(out, float)
    assert out == float(value)


@pytest.mark.parametrize(("text", "si"), [("0.5", 0.5), (" 24 ", 24.0), ("-1e-3", -1e-3), ("7.", 7.0)])
@pytest.mark.parametrize("dimension", ["length", "mass", "angle", "speed"])
def test_bare_numeric_strings_are_si(text, si, dimension):
    assert parse_quantity(text, dimension) == si


def test_bare_number_dimensionless():
    assert parse_quantity("0.35", "dimensionless") == 0.35


# --- errors ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "dimension", "found"),
    [
        ("24 m", "mass", "length"),
        ("50 g", "length", "mass"),
        ("20 s", "angle", "time"),
        ("1.0 m/s^2", "speed", "acceleration"),
        ("0.6 Nm/rad", "damping", "stiffness"),
        ("20 deg", "length", "angle"),
    ],
)
def test_wrong_dimension_names_the_unit_and_the_dimension(text, dimension, found):
    unit = text.split(" ", 1)[1]
    with pytest.raises(ValueError) as ei:
        parse_quantity(text, dimension)
    msg = str(ei.value)
    assert repr(unit) in msg  # the unit as written
    assert found in msg  # the dimension that unit belongs to
    assert f"this field is a {dimension}" in msg  # the dimension that was expected
    # and it lists what would have been accepted
    some_accepted = next(u for u in _UNITS[dimension] if u)
    assert repr(some_accepted) in msg


def test_24_m_for_a_mass_exact_message():
    with pytest.raises(ValueError, match=r"'24 m' has a unit of length \('m'\); this field is a mass"):
        parse_quantity("24 m", "mass")


@pytest.mark.parametrize("text", ["", "   ", "abc", "m 5", "cm", "--1 m", "1e m", "five cm", "e5 m"])
def test_malformed_strings(text):
    with pytest.raises(ValueError, match="not a number with a unit|unknown unit"):
        parse_quantity(text, "length")


@pytest.mark.parametrize("text", ["5 furlongs", "5 5 m", "5 cm cm", "24 G"])
def test_unknown_units_are_named(text):
    with pytest.raises(ValueError, match="unknown unit") as ei:
        parse_quantity(text, "length" if "G" not in text else "mass")
    assert "takes one of" in str(ei.value)


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan"), "inf", "nan", "-inf m", "1e400 m", "1e999"])
def test_inf_and_nan_are_rejected(value):
    with pytest.raises(ValueError):
        parse_quantity(value, "length")


@pytest.mark.parametrize("value", [None, True, False, [1, 2], {"a": 1}, b"5 m"])
def test_non_numbers_are_rejected(value):
    with pytest.raises(ValueError, match="expected a length"):
        parse_quantity(value, "length")


def test_unknown_dimension_is_a_programming_error():
    with pytest.raises(KeyError):
        parse_quantity(1.0, "colour")


# --- the pydantic annotated types ------------------------------------------------------------------------------------


class _M(BaseModel):
    x: Length
    m: Mass
    d: Damping


def test_annotated_types_in_a_model():
    m = _M(x="50 cm", m="24 g", d="0.6 Nm s/rad")
    assert (m.x, m.m, m.d) == (pytest.approx(0.5), pytest.approx(0.024), pytest.approx(0.6))
    assert m.model_dump(mode="json") == {"x": m.x, "m": m.m, "d": m.d}


def test_annotated_type_error_carries_the_reason():
    with pytest.raises(ValidationError) as ei:
        _M(x="50 cm", m="24 m", d=0.6)
    errs = ei.value.errors()
    assert errs[0]["loc"] == ("m",)
    assert "has a unit of length" in errs[0]["msg"]


# --- round trip -------------------------------------------------------------------------------------------------------

_UNIT_CASES = [(dim, unit, factor) for dim, table in _UNITS.items() for unit, factor in table.items() if unit]


@given(
    x=st.floats(min_value=-1e12, max_value=1e12, allow_nan=False, allow_infinity=False),
    case=st.sampled_from(_UNIT_CASES),
    sep=st.sampled_from([" ", "", "  "]),
)
def test_round_trip_number_string_si(x, case, sep):
    dim, unit, factor = case
    text = f"{x!r}{sep}{unit}"
    assert parse_quantity(text, dim) == x * factor
    # and the SI value itself, as a number or a bare string, is taken as it is
    si = parse_quantity(text, dim)
    assert parse_quantity(si, dim) == si
    assert parse_quantity(repr(si), dim) == si


@given(x=st.integers(min_value=-(10**15), max_value=10**15), case=st.sampled_from(_UNIT_CASES))
def test_round_trip_integers(x, case):
    dim, unit, factor = case
    assert parse_quantity(f"{x} {unit}", dim) == float(x) * factor


def test_huge_integer_is_a_value_error():
    with pytest.raises(ValueError):
        parse_quantity(10**400, "mass")
