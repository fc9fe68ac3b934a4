"""Trajectory cases: the columns of ``tmjax.simulate``'s input, defaults, units and validation.

A case is one row: the missile, the tornado, the initial conditions and the model
choices. Numeric columns are SI (angles in degrees, as the report's inputs); a spec file
or a dict may also give them as quantity strings ("225 mph", "0.1 mi", "-10 rpm"),
which :func:`normalise_cases` converts. Every value is checked against its documented
range *before anything is compiled*, with an error naming the column and the row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from .constants import (
    DEFAULT_ALPHA,
    DEFAULT_BETA,
    DEFAULT_LATITUDE_DEG,
    DEFAULT_NU0,
    G0,
    RHO_AIR_REPORT,
)
from .dynamics import FORMULATIONS
from .missiles import CG_CONSTRUCTIONS, catalogue
from .units import FOOT, MILE, MPH, to_si

__all__ = ["Field", "FIELDS", "NUMERIC_FIELDS", "STRING_FIELDS", "CaseError", "normalise_cases"]


class CaseError(ValueError):
    """A case table is invalid (message names the column and the row)."""


@dataclass(frozen=True)
class Field:
    name: str
    kind: str  # quantity kind for units.to_si, or "string"
    default: object
    unit: str  # SI unit of the column in the DataFrame
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    doc: str = ""


_NAN = float("nan")

#: Every case column. Ranges are the validity ranges of the model as implemented
#: (documented in the README); the defaults are the report's Section IV-B4 base case for
#: the 12-in pipe in the JPL tornado (V_max 225 mph, r1 0.1 mi, u_tc 30 mph, release 10 ft
#: high, u0 = w0 = 40 mph, yaw 90 deg, just inside r1 due south of the centre).
FIELDS: tuple[Field, ...] = (
    Field("missile", "string", "pipe12", "", doc="catalogue key"),
    Field("vmax", "speed", 225 * MPH, "m/s", 0.0, 200.0, True, "maximum tangential wind speed V_max"),
    Field("r1", "length", 0.1 * MILE, "m", 0.0, 3000.0, True, "core radius r1"),
    Field("utc", "speed", 30 * MPH, "m/s", -100.0, 100.0, doc="storm translation, east"),
    Field("vtc", "speed", 0.0, "m/s", -100.0, 100.0, doc="storm translation, north"),
    Field("xtc0", "length", 0.0, "m", -1e5, 1e5, doc="storm centre at t=0, east of the release point"),
    Field("ytc0", "length", 0.0999 * MILE, "m", -1e5, 1e5, doc="storm centre at t=0, north of the release point"),
    Field("latitude", "angle", DEFAULT_LATITUDE_DEG, "deg", 0.0, 90.0, True, "latitude (Omega = Omega_e sin phi)"),
    Field("nu0", "kinematic_viscosity", DEFAULT_NU0, "m^2/s", 0.0, 1e3, True, "eddy viscosity aloft nu_0"),
    Field("alpha", "length", DEFAULT_ALPHA, "m", 0.0, 1e3, True, "eddy-viscosity length alpha"),
    Field("beta", "length", DEFAULT_BETA, "m", 0.0, 1e4, True, "eddy-viscosity length beta"),
    Field("z0", "length", 10 * FOOT, "m", 0.0, 5000.0, True, "release height of the reference point"),
    Field("u0", "speed", 40 * MPH, "m/s", -300.0, 300.0, doc="initial velocity, east"),
    Field("v0", "speed", 0.0, "m/s", -300.0, 300.0, doc="initial velocity, north"),
    Field("w0", "speed", 40 * MPH, "m/s", -300.0, 300.0, doc="initial velocity, up"),
    Field("yaw", "angle", 90.0, "deg", -360.0, 360.0, doc="initial yaw psi (nose right +)"),
    Field("pitch", "angle", 0.0, "deg", -360.0, 360.0, doc="initial pitch theta (nose up +)"),
    Field("roll", "angle", 0.0, "deg", -360.0, 360.0, doc="initial roll phi (left side up +)"),
    Field("p0", "rate", 0.0, "rad/s", -200.0, 200.0, doc="initial body rate about x"),
    Field("q0", "rate", 0.0, "rad/s", -200.0, 200.0, doc="initial body rate about y (left)"),
    Field("r0", "rate", 0.0, "rad/s", -200.0, 200.0, doc="initial body rate about z"),
    Field("cg_offset", "dimensionless", 0.0, "-", -0.45, 0.45, doc="CG offset, fraction of length, + toward the nose"),
    Field("dof", "dimensionless", 6, "-", doc="6 (rigid body) or 3 (point mass)"),
    Field("flight_parameter", "flight_parameter", _NAN, "m^2/kg", 0.0, 10.0, True, "3-DOF C_D A / m"),
    Field("mass", "mass", _NAN, "kg", 0.0, 1e6, True, "missile mass (NaN: catalogue weight)"),
    Field("regime", "string", "", "", doc="supercritical | subcritical (cylinders; '' = missile default)"),
    Field("formulation", "string", "newton-euler", "", doc="newton-euler | jpl1978"),
    Field("cg_construction", "string", "added-mass", "", doc="added-mass | fixed-total (MODEL_NOTES D7)"),
    Field("t_max", "time", 60.0, "s", 0.0, 600.0, True, "maximum flight time"),
    Field("density", "density", RHO_AIR_REPORT, "kg/m^3", 0.0, 5.0, True, "air density (report: 0.0807223 lbm/ft^3)"),
    Field("gravity", "acceleration", G0, "m/s^2", 0.0, 100.0, True, "gravitational acceleration"),
)

FIELD_BY_NAME = {f.name: f for f in FIELDS}
STRING_FIELDS = tuple(f.name for f in FIELDS if f.kind == "string")
NUMERIC_FIELDS = tuple(f.name for f in FIELDS if f.kind != "string")
#: Columns that define the compiled program (cases are grouped by them).
GROUP_FIELDS = ("missile", "regime", "dof", "formulation", "cg_construction")


def _convert(value, field: Field, row) -> object:
    if field.kind == "string":
        if not isinstance(value, str):
            raise CaseError(f"column {field.name!r}, row {row}: expected a string, got {value!r}")
        return value
    if isinstance(value, float) and math.isnan(value):
        return value
    try:
        return to_si(value, field.kind, field=f"column {field.name!r}, row {row}")
    except ValueError as exc:
        raise CaseError(str(exc)) from None


def normalise_cases(cases) -> pd.DataFrame:
    """Validate ``cases`` and return a DataFrame with every column, in SI, defaults filled.

    Parameters
    ----------
    cases : pandas.DataFrame, dict (one case) or list of dicts

    Raises
    ------
    CaseError
        Unknown column, unparseable quantity or value out of range (names column and row).
    """
    if isinstance(cases, dict):
        cases = [cases]
    if isinstance(cases, list | tuple):
        frame = pd.DataFrame.from_records(list(cases))
    elif isinstance(cases, pd.DataFrame):
        frame = cases.reset_index(drop=True).copy()
    else:
        raise CaseError("cases must be a pandas DataFrame, a dict or a list of dicts")
    if len(frame) == 0:
        raise CaseError("cases: no rows")
    unknown = [c for c in frame.columns if c not in FIELD_BY_NAME]
    if unknown:
        raise CaseError(f"unknown column(s) {unknown}; valid columns: {[f.name for f in FIELDS]}")
    out = {}
    for field in FIELDS:
        if field.name in frame.columns:
            col = frame[field.name].tolist()
            values = []
            for i, v in enumerate(col):
                if v is None or (isinstance(v, float) and math.isnan(v)):
                    v = field.default  # missing cell -> documented default
                values.append(_convert(v, field, i))
        else:
            values = [field.default] * len(frame)
        out[field.name] = values
    df = pd.DataFrame(out)
    _check_ranges(df)
    return df


def _check_ranges(df: pd.DataFrame) -> None:
    cat = catalogue()
    for i, row in df.iterrows():
        if row["missile"] not in cat:
            raise CaseError(f"column 'missile', row {i}: unknown missile {row['missile']!r}; valid: {sorted(cat)}")
        if row["formulation"] not in FORMULATIONS:
            raise CaseError(f"column 'formulation', row {i}: {row['formulation']!r}; valid: {list(FORMULATIONS)}")
        if row["cg_construction"] not in CG_CONSTRUCTIONS:
            raise CaseError(f"column 'cg_construction', row {i}: {row['cg_construction']!r}; valid: {list(CG_CONSTRUCTIONS)}")
        entry = cat[row["missile"]]
        if row["regime"] and entry["shape"] == "cylinder" and row["regime"] not in entry["aero"]:
            raise CaseError(f"column 'regime', row {i}: {row['regime']!r} not available for {row['missile']}; valid: {sorted(entry['aero'])}")
        if row["dof"] not in (3, 6):
            raise CaseError(f"column 'dof', row {i}: must be 3 or 6, got {row['dof']!r}")
        for field in FIELDS:
            if field.kind == "string" or field.name == "dof":
                continue
            v = float(row[field.name])
            if math.isnan(v):
                if field.name == "flight_parameter" and row["dof"] == 3:
                    raise CaseError(f"column 'flight_parameter', row {i}: required for dof = 3 (C_D A/m in m^2/kg)")
                if field.name in ("flight_parameter", "mass"):
                    continue
                raise CaseError(f"column {field.name!r}, row {i}: NaN")
            low_bad = v <= field.lo if field.lo_open else v < field.lo
            if low_bad or v > field.hi or not math.isfinite(v):
                bracket = "(" if field.lo_open else "["
                raise CaseError(
                    f"column {field.name!r}, row {i}: {v} {field.unit} outside the allowed range "
                    f"{bracket}{field.lo}, {field.hi}] {field.unit}"
                )
