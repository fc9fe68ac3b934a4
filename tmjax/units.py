"""Units: SI inside tmjax, explicit units at the edges.

Every quantity that enters tmjax from a file or a user may be a string with its unit
("225 mph", "0.1 mi", "-10 rpm", "0.0131 ft**2/lb") or a plain number already in SI.
Parsing uses :mod:`pint`; the conversion factors below are the exact definitions
(international foot and pound) used for comparisons with the 1978 report, which works
in English units.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
import pint

# Exact definitions (NIST SP 811): international foot and avoirdupois pound.
FOOT = 0.3048  # [m]
MILE = 5280.0 * FOOT  # [m]
MPH = MILE / 3600.0  # [m/s]
POUND_MASS = 0.45359237  # [kg]
SLUG_FT2 = None  # not used: inertias are given in lbm ft^2 in the report
LBM_FT2 = POUND_MASS * FOOT**2  # [kg m^2]
FT2_PER_LB = FOOT**2 / POUND_MASS  # flight parameter ft^2/lb -> m^2/kg
RPM = 2.0 * np.pi / 60.0  # [rad/s]


@lru_cache(maxsize=1)
def registry() -> pint.UnitRegistry:
    """The shared pint registry (``lb`` is the pound *mass*, as in the report's ``lbm``)."""
    ureg = pint.UnitRegistry()
    ureg.define("lbm = pound")
    return ureg


# SI unit of every dimensional quantity tmjax accepts, by the kind of field.
SI_UNITS = {
    "length": "m",
    "area": "m**2",
    "density": "kg/m**3",
    "acceleration": "m/s**2",
    "speed": "m/s",
    "angle": "deg",  # angles stay in degrees in the case table (documented per column)
    "rate": "rad/s",
    "mass": "kg",
    "time": "s",
    "kinematic_viscosity": "m**2/s",
    "flight_parameter": "m**2/kg",
    "dimensionless": "",
}


def to_si(value: Any, kind: str, *, field: str = "value") -> float:
    """Convert ``value`` (number in SI, or a string/pint quantity with a unit) to SI.

    Parameters
    ----------
    value : float, int, str or pint.Quantity
        ``"225 mph"``, ``"0.1 mi"``, ``"45 deg"`` or a plain number (taken as SI already,
        degrees for angles).
    kind : str
        One of the keys of :data:`SI_UNITS`.
    field : str
        Name used in error messages.

    Returns
    -------
    float
        The value in the SI unit of ``kind`` (degrees for angles).
    """
    if kind not in SI_UNITS:
        raise ValueError(f"unknown quantity kind {kind!r}; valid kinds: {sorted(SI_UNITS)}")
    target = SI_UNITS[kind]
    ureg = registry()
    if isinstance(value, bool):
        raise ValueError(f"{field}: expected a number or a quantity string, got {value!r}")
    if isinstance(value, int | float | np.floating | np.integer):
        return float(value)
    if isinstance(value, str):
        try:
            q = ureg.Quantity(value.strip())
        except Exception as exc:  # pint raises several exception types
            raise ValueError(f"{field}: cannot parse quantity {value!r} ({exc})") from None
    elif isinstance(value, pint.Quantity):
        q = value
    else:
        raise ValueError(f"{field}: expected a number or a quantity string, got {value!r}")
    if not isinstance(q, pint.Quantity):  # a bare number in a string, e.g. "3"
        return float(q)
    if target == "":
        if not q.dimensionless:
            raise ValueError(f"{field}: expected a dimensionless number, got {value!r}")
        return float(q.to("").magnitude)
    try:
        return float(q.to(target).magnitude)
    except pint.DimensionalityError:
        raise ValueError(
            f"{field}: {value!r} has units {q.units:~} but a {kind} in {target} is expected"
        ) from None


# ---- English-unit helpers for comparison with the report --------------------------------

def ft(x_m):
    """Metres to feet."""
    return np.asarray(x_m) / FOOT


def ft_per_s(v_m_s):
    """Metres per second to feet per second."""
    return np.asarray(v_m_s) / FOOT


def mph(v_m_s):
    """Metres per second to miles per hour."""
    return np.asarray(v_m_s) / MPH
