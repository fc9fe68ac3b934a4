"""Trajectory cases: the columns of ``tmjax.simulate``'s input, defaults, units and validation.

A case is one row: the missile, the tornado, the initial conditions and the model
choices. Numeric columns are SI (angles in degrees, as the report's inputs; body rates in
rad/s); a spec file or a dict may also give them as quantity strings ("225 mph", "0.1 mi",
"-10 rpm", "2 Hz" = 2 rev/s), which :func:`normalise_cases` converts with the strict
grammar of :mod:`tmjax.units` (nothing is evaluated). Every value is checked against its
documented range *before anything is compiled*, with an error naming the column and the
row. Nothing is filled in silently:

* a column left out (or a key missing from a row's dict) takes its documented default;
* a cell that is present must hold a value: ``None``, ``pd.NA``, NaN and +-inf are errors,
  except NaN where the column documents a meaning for it (:attr:`Field.nan`: ``mass``
  NaN = the catalogue weight, ``flight_parameter`` NaN = none, allowed for 6-DOF rows);
* duplicate or unknown columns, rows that are not dicts and tables of no rows are errors.

Physical ranges (the report's values are the anchor; :data:`FIELDS` holds them):

==============  ==================  =====================================================
column          allowed             why
==============  ==================  =====================================================
vmax            (0, 150] m/s        report 50-300 mph (22-134 m/s); the highest measured
                                    tornado wind is ~135 m/s (Bridge Creek-Moore, 1999)
r1              [10, 2000] m        report 150 ft-0.2 mi (46-322 m); a 10 m core is
                                    smaller, 2 km larger than any recorded core radius
utc, vtc        [-50, 50] m/s       report 15-90 mph (<= 40 m/s); the fastest recorded
                                    storm translation is ~32 m/s (73 mph)
xtc0, ytc0      [-100, 100] km      beyond it no storm reaches the release point within
                                    t_max <= 600 s at <= 50 m/s translation + r0
latitude        [10, 90] deg        the report states none (default 35); Omega = Omega_e
                                    sin(phi) -> 0 at the equator makes gamma -> 0 and
                                    r0 -> infinity
nu0             [1e-3, 10] m^2/s    report 1 ft^2/s = 0.093 m^2/s; see the updraft rule
alpha           [0.01, 30] m        report 3.5 ft = 1.07 m; must be < beta
beta            [1, 3000] m         report 270 ft = 82.3 m
density         [0.3, 2.0] kg/m^3   report 1.293 kg/m^3 (0 degC, 1 atm); 0.3 ~ 10 km alt.
gravity         [9.7, 9.9] m/s^2    Earth's surface gravity (9.78-9.83); report 9.80665
z0              (0, 1000] m         report 3-131 ft; above ~1 km the near-ground field
                                    is no model of a tornado
profile_height  (0, 1000] m         z_g of the Rankine fields' boundary-layer factor
profile_exp..   (0, 1]              power-law exponent n (1 = linear, -> 0 = no profile)
roughness_len.  (0, 10] m           log-law z_0, < profile_height (10 m: dense city)
friction        [0, 2]              Coulomb coefficient of the ground (tmjax.liftoff);
                                    ~0.4-0.8 for steel, wood or tyres on concrete or soil
==============  ==================  =====================================================

**Wind fields** (column ``wind_field``, :mod:`tmjax.fields`, docs/wind_fields_and_missiles.md):
``report`` (default), ``rankine`` (``vmax`` = V_rot, ``r1`` = r_max), ``uniform``,
``rg1.76-I/II/III`` (presets: those rows take the region's V_rot, R_m and translational
speed as the defaults of ``vmax``, ``r1``, ``utc``, ``vtc`` = 0, and start at r = R_m due
south, ``xtc0`` = 0, ``ytc0`` = R_m; given columns win) and registered user fields. The
alpha < beta and updraft checks below concern ``wind_field = "report"`` rows only.

**Ground effect** (columns ``ground_effect``, ``height_rule``; docs/ground_effect.md):
``ground_effect = "on"`` adds the report's ground-plane tables (Appendix C) to the free-air
coefficients (6-DOF cylinders, plank and car only); ``height_rule`` (``strip`` default,
``mid``, ``lowest``; :data:`tmjax.ground_effect.HEIGHT_RULES`) says how a body tilted to
the ground reads their heights. Both define the compiled program (:data:`GROUP_FIELDS`);
``height_rule`` is validated on every row and has no effect where ground effect is off.

**Updraft rule** (cross-column, :func:`updraft_ratio`). The core updraft aloft implied by
eq. II-3 is w = V_max * 2 * w_tilde(z -> infinity) (:func:`tmjax.wind_field.
vertical_profile`, evaluated here); w_tilde grows without bound with nu0 / (r1 sqrt(sin
latitude)) and with alpha/beta. Computed with ``tmjax.wind_field``: the JPL tornado (r1
0.1 mi, nu0 1 ft^2/s, latitude 35) gives w / V_max = 0.29, the report's Region I-III
storms (r1 = 150 ft) 1.02; nu0 = 1000 m^2/s (the old upper bound) at r1 = 0.1 mi gives
23 (2.8 km/s at 300 mph). A case must satisfy **w / V_max <= 1.5** (:data:`MAX_UPDRAFT_
RATIO`: every report storm with 50 % margin; with V_max <= 150 m/s no updraft exceeds
225 m/s). Within the box above this rule is what bounds nu0 for a given r1: at r1 = 0.1
mi, nu0 <= ~0.5 m^2/s; at 46 m, nu0 <= ~0.14 m^2/s. ``tests/test_hardening.py`` checks
the rule against ``tmjax.wind_field`` directly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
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
from .fields import PROFILES, boundary_layer_defaults, field_names, preset_defaults, region_of
from .ground_effect import (
    GROUND_EFFECT_MODES,
    HEIGHT_RULES,
    default_height_rule,
    supports_ground_effect,
)
from .missiles import CG_CONSTRUCTIONS, catalogue, missile_entry
from .units import FOOT, MILE, MPH, UnitError, _show, to_si

__all__ = [
    "Field",
    "FIELDS",
    "NUMERIC_FIELDS",
    "STRING_FIELDS",
    "CaseError",
    "normalise_cases",
    "normalise_columns",
    "updraft_ratio",
    "MAX_UPDRAFT_RATIO",
]


class CaseError(ValueError):
    """A case table is invalid (message names the column and the row)."""


@dataclass(frozen=True)
class Field:
    """One case column: quantity kind, default, SI unit, allowed range and documentation.

    ``nan`` is the documented meaning of a NaN cell ("" = NaN is an error).
    """

    name: str
    kind: str  # quantity kind for units.to_si, or "string"
    default: object
    unit: str  # SI unit of the column in the DataFrame
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    doc: str = ""
    nan: str = ""


_NAN = float("nan")

#: Updraft aloft in the core over V_max allowed (module docstring, "Updraft rule").
MAX_UPDRAFT_RATIO = 1.5

_BL = boundary_layer_defaults()

#: Every case column. Ranges are the validity ranges of the model as implemented
#: (module docstring and README); the defaults are the report's Section IV-B4 base case for
#: the 12-in pipe in the JPL tornado (V_max 225 mph, r1 0.1 mi, u_tc 30 mph, release 10 ft
#: high, u0 = w0 = 40 mph, yaw 90 deg, just inside r1 due south of the centre).
FIELDS: tuple[Field, ...] = (
    Field("missile", "string", "pipe12", "", doc="catalogue key"),
    Field(
        "vmax", "speed", 225 * MPH, "m/s", 0.0, 150.0, True, "maximum tangential wind speed V_max"
    ),
    Field("r1", "length", 0.1 * MILE, "m", 10.0, 2000.0, doc="core radius r1"),
    Field("utc", "speed", 30 * MPH, "m/s", -50.0, 50.0, doc="storm translation, east"),
    Field("vtc", "speed", 0.0, "m/s", -50.0, 50.0, doc="storm translation, north"),
    Field(
        "xtc0", "length", 0.0, "m", -1e5, 1e5, doc="storm centre at t=0, east of the release point"
    ),
    Field(
        "ytc0",
        "length",
        0.0999 * MILE,
        "m",
        -1e5,
        1e5,
        doc="storm centre at t=0, north of the release point",
    ),
    Field(
        "latitude",
        "angle",
        DEFAULT_LATITUDE_DEG,
        "deg",
        10.0,
        90.0,
        doc="latitude (Omega = Omega_e sin phi)",
    ),
    Field(
        "nu0",
        "kinematic_viscosity",
        DEFAULT_NU0,
        "m^2/s",
        1e-3,
        10.0,
        doc="eddy viscosity aloft nu_0",
    ),
    Field(
        "alpha",
        "length",
        DEFAULT_ALPHA,
        "m",
        0.01,
        30.0,
        doc="eddy-viscosity length alpha (< beta)",
    ),
    Field("beta", "length", DEFAULT_BETA, "m", 1.0, 3000.0, doc="eddy-viscosity length beta"),
    Field(
        "z0", "length", 10 * FOOT, "m", 0.0, 1000.0, True, "release height of the reference point"
    ),
    Field("u0", "speed", 40 * MPH, "m/s", -300.0, 300.0, doc="initial velocity, east"),
    Field("v0", "speed", 0.0, "m/s", -300.0, 300.0, doc="initial velocity, north"),
    Field("w0", "speed", 40 * MPH, "m/s", -300.0, 300.0, doc="initial velocity, up"),
    Field("yaw", "angle", 90.0, "deg", -360.0, 360.0, doc="initial yaw psi (nose right +)"),
    Field("pitch", "angle", 0.0, "deg", -360.0, 360.0, doc="initial pitch theta (nose up +)"),
    Field("roll", "angle", 0.0, "deg", -360.0, 360.0, doc="initial roll phi (left side up +)"),
    Field("p0", "rate", 0.0, "rad/s", -200.0, 200.0, doc="initial body rate about x"),
    Field("q0", "rate", 0.0, "rad/s", -200.0, 200.0, doc="initial body rate about y (left)"),
    Field("r0", "rate", 0.0, "rad/s", -200.0, 200.0, doc="initial body rate about z"),
    Field(
        "cg_offset",
        "dimensionless",
        0.0,
        "-",
        -0.45,
        0.45,
        doc="CG offset, fraction of length, + toward the nose",
    ),
    Field("dof", "dimensionless", 6, "-", 3, 6, doc="6 (rigid body) or 3 (point mass)"),
    Field(
        "flight_parameter",
        "flight_parameter",
        _NAN,
        "m^2/kg",
        0.0,
        10.0,
        True,
        "3-DOF C_D A / m",
        nan="none (6-DOF rows; required for dof = 3)",
    ),
    Field("mass", "mass", _NAN, "kg", 0.0, 1e6, True, "missile mass", nan="the catalogue weight"),
    Field(
        "regime",
        "string",
        "",
        "",
        doc="supercritical | subcritical (cylinders; '' = missile default)",
    ),
    Field(
        "formulation", "string", "newton-euler", "", doc="newton-euler | jpl1978 | jpl1978-physical"
    ),
    Field(
        "cg_construction",
        "string",
        "added-mass",
        "",
        doc="added-mass | fixed-total (docs/model.md §cg-offset)",
    ),
    Field("t_max", "time", 60.0, "s", 0.0, 600.0, True, "maximum flight time"),
    Field(
        "density",
        "density",
        RHO_AIR_REPORT,
        "kg/m^3",
        0.3,
        2.0,
        doc="air density (report: 0.0807223 lbm/ft^3)",
    ),
    Field("gravity", "acceleration", G0, "m/s^2", 9.7, 9.9, doc="gravitational acceleration"),
    Field(
        "wind_field",
        "string",
        "report",
        "",
        doc="report | rankine | uniform | rg1.76-I | rg1.76-II | rg1.76-III | a registered "
        "name (tmjax.fields; docs/wind_fields_and_missiles.md)",
    ),
    Field(
        "profile",
        "string",
        "none",
        "",
        doc="boundary-layer factor of the Rankine fields: none | power | log",
    ),
    Field(
        "profile_height",
        "length",
        _BL["profile_height"],
        "m",
        0.0,
        1000.0,
        True,
        "height z_g above which the profile factor is 1 (Rankine fields)",
    ),
    Field(
        "profile_exponent",
        "dimensionless",
        _BL["profile_exponent"],
        "-",
        0.0,
        1.0,
        True,
        "exponent n of the power-law profile (z/z_g)^n",
    ),
    Field(
        "roughness_length",
        "length",
        _BL["roughness_length"],
        "m",
        0.0,
        10.0,
        True,
        "roughness length z_0 of the log-law profile (< profile_height)",
    ),
    Field(
        "friction",
        "dimensionless",
        0.5,
        "-",
        0.0,
        2.0,
        doc="Coulomb friction coefficient of the ground under a body at rest (tmjax.liftoff; "
        "tmjax.contact); 0.5 ~ steel or wood on concrete or soil",
    ),
    Field(
        "ground_effect",
        "string",
        "off",
        "",
        doc="off | on: height-dependent coefficients from the report's ground-plane tables "
        "(tmjax.ground_effect; docs/ground_effect.md); off = the report's free-air model",
    ),
    Field(
        "height_rule",
        "string",
        default_height_rule(),
        "",
        doc="strip | mid | lowest: the height of a body tilted to the ground in the "
        "ground-plane tables (tmjax.ground_effect.HEIGHT_RULES; docs/ground_effect.md 'h'); "
        "used where ground_effect = on",
    ),
)

FIELD_BY_NAME = {f.name: f for f in FIELDS}
STRING_FIELDS = tuple(f.name for f in FIELDS if f.kind == "string")
NUMERIC_FIELDS = tuple(f.name for f in FIELDS if f.kind != "string")
#: Columns that define the compiled program (cases are grouped by them).
GROUP_FIELDS = (
    "missile",
    "regime",
    "dof",
    "formulation",
    "cg_construction",
    "wind_field",
    "profile",
    "ground_effect",
    "height_rule",
)
#: Columns whose defaults a design-basis preset field sets (tmjax.fields.preset_defaults).
PRESET_FIELDS = ("vmax", "r1", "utc", "vtc", "xtc0", "ytc0")

_MISSING = object()  # a key absent from one row's dict: the column's default


def range_text(field: Field) -> str:
    """The allowed range of a numeric column, e.g. "(0.0, 150.0] m/s"."""
    bracket = "(" if field.lo_open else "["
    return f"{bracket}{field.lo}, {field.hi}] {field.unit}".rstrip()


def in_range(field: Field, v) -> np.ndarray:
    """Elementwise: ``v`` (SI) lies in the column's allowed range (NaN and inf do not)."""
    v = np.asarray(v, dtype=float)
    with np.errstate(invalid="ignore"):
        low_ok = v > field.lo if field.lo_open else v >= field.lo
        return low_ok & (v <= field.hi) & np.isfinite(v)


def _is_missing_marker(v) -> bool:
    """None, pd.NA, pd.NaT and friends: a present cell without a value."""
    if v is None or v is pd.NA or v is pd.NaT:
        return True
    try:
        return bool(pd.isna(v)) and not isinstance(v, float | np.floating)
    except (TypeError, ValueError):
        return False


def _where(label: str, i: int) -> str:
    return f"{label} {i}"


def _convert_numeric(field: Field, values, label: str, offset: int) -> np.ndarray:
    """One numeric column (list with _MISSING markers, or an array) -> float64 array (SI)."""
    if isinstance(values, np.ndarray) and values.dtype.kind in "fiu":
        out = values.astype(float, copy=True)
    else:
        out = np.empty(len(values), dtype=float)
        for i, v in enumerate(values):
            where = f"column {field.name!r}, {_where(label, i + offset)}"
            if v is _MISSING:
                out[i] = field.default
            elif _is_missing_marker(v):
                raise CaseError(
                    f"{where}: {v!r} is not a value (allowed: {range_text(field)}; "
                    f"leave the column or key out for the default "
                    f"{field.default!r} {field.unit})"
                )
            elif isinstance(v, float | np.floating) and math.isnan(v):
                out[i] = _NAN
            else:
                try:
                    out[i] = to_si(v, field.kind, field=where)
                except UnitError as exc:
                    raise CaseError(f"{exc}; allowed: {range_text(field)}") from None
    nan = np.isnan(out)
    if nan.any() and not field.nan:
        i = int(np.argmax(nan))
        raise CaseError(
            f"column {field.name!r}, {_where(label, i + offset)}: NaN is not a value "
            f"(allowed: {range_text(field)}; leave the column or key out for the "
            f"default {field.default!r} {field.unit})"
        )
    return out


def _convert_string(field: Field, values, label: str, offset: int) -> list:
    out = []
    for i, v in enumerate(values):
        if v is _MISSING:
            out.append(field.default)
        elif isinstance(v, str):
            out.append(str(v))
        else:
            raise CaseError(
                f"column {field.name!r}, {_where(label, i + offset)}: expected a "
                f"string, got {_show(v)}"
            )
    return out


#: unknown columns named in an error (the rest are counted), so that the message stays one
#: readable line whatever the table (tests/test_hardening_fuzz.py)
_SHOWN = 3


def _valid_columns() -> str:
    return ", ".join(f.name for f in FIELDS)


def _raw_columns(cases) -> tuple[dict, int]:
    """The columns of ``cases`` as {name: list or array}, checked for container type,
    unknown and duplicate columns; a key missing from a row's dict is _MISSING."""
    if isinstance(cases, pd.Series):
        cases = cases.to_dict()
    if isinstance(cases, Mapping):
        cases = [cases]
    if isinstance(cases, pd.DataFrame):
        names = list(cases.columns)
        dup = sorted({repr(c) for c in names if names.count(c) > 1})
        if dup:
            raise CaseError(f"duplicate column(s) {', '.join(dup)}: each column may appear once")
        bad = [c for c in names if not isinstance(c, str) or c not in FIELD_BY_NAME]
        if bad:
            more = f" and {len(bad) - _SHOWN} more" if len(bad) > _SHOWN else ""
            raise CaseError(
                f"unknown column(s) {[_show(c) for c in bad[:_SHOWN]]}{more}; "
                f"valid columns: {_valid_columns()}"
            )
        columns = {}
        for c in names:
            col = cases[c]
            columns[c] = col.to_numpy() if col.dtype.kind in "fiu" else col.tolist()
        return columns, len(cases)
    if isinstance(cases, Sequence) and not isinstance(cases, str | bytes | bytearray):
        rows = list(cases)
        keys: dict = {}
        for i, row in enumerate(rows):
            if not isinstance(row, Mapping):
                raise CaseError(f"cases[{i}]: expected a dict (one case), got {_show(row)}")
            for k in row:
                if not isinstance(k, str) or k not in FIELD_BY_NAME:
                    raise CaseError(
                        f"cases[{i}]: unknown column {_show(k)}; valid columns: {_valid_columns()}"
                    )
                keys[k] = None
        columns = {k: [row.get(k, _MISSING) for row in rows] for k in keys}
        return columns, len(rows)
    raise CaseError(
        "cases must be a pandas DataFrame, a dict (one case) or a list of dicts, "
        f"got {type(cases).__name__}"
    )


def normalise_cases(cases) -> pd.DataFrame:
    """Validate ``cases`` and return a DataFrame with every column, in SI, defaults filled.

    Parameters
    ----------
    cases : pandas.DataFrame, dict (one case) or list of dicts

    Raises
    ------
    CaseError
        Wrong container, unknown or duplicate column, a cell without a value (None, NaN
        where NaN has no documented meaning, inf), unparseable quantity, value out of range,
        or an inconsistent combination (names the column and the row).
    """
    columns, n = _raw_columns(cases)
    return normalise_columns(columns, n)


def normalise_columns(
    columns: dict, n: int, *, label: str = "row", offset: int = 0
) -> pd.DataFrame:
    """:func:`normalise_cases` for columns already gathered: {name: list or array of n}.

    ``label`` and ``offset`` name rows in errors (``"case", start`` for a chunk of a sweep:
    row i is reported as case offset + i).
    """
    if n == 0:
        raise CaseError("cases: no rows")
    out = {}
    columns = _with_preset_defaults(columns, n, label, offset)
    for field in FIELDS:
        values = columns.get(field.name)
        if values is None:
            out[field.name] = (
                [field.default] * n
                if field.kind == "string"
                else np.full(n, field.default, dtype=float)
            )
        elif len(values) != n:
            raise CaseError(f"column {field.name!r}: {len(values)} values for {n} rows")
        elif field.kind == "string":
            out[field.name] = _convert_string(field, values, label, offset)
        else:
            out[field.name] = _convert_numeric(field, values, label, offset)
    check_columns(out, n, label=label, offset=offset)
    out["dof"] = out["dof"].astype(np.int64)
    return pd.DataFrame(out)


def _with_preset_defaults(columns: dict, n: int, label: str, offset: int) -> dict:
    """Rows whose ``wind_field`` is a design-basis preset (``rg1.76-I`` ...) take the preset's
    values as the defaults of :data:`PRESET_FIELDS`: where such a column is left out, or a
    row's dict lacks the key. Values given explicitly are kept."""
    wf = columns.get("wind_field")
    if wf is None:
        return columns
    if len(wf) != n:
        raise CaseError(f"column 'wind_field': {len(wf)} values for {n} rows")
    names = _convert_string(FIELD_BY_NAME["wind_field"], wf, label, offset)
    presets = {i: preset_defaults(name) for i, name in enumerate(names) if region_of(name)}
    if not presets:
        return columns
    columns = dict(columns)
    for name in PRESET_FIELDS:
        values = columns.get(name)
        if values is None:
            values = [_MISSING] * n
        elif isinstance(values, np.ndarray):
            continue  # a numeric column given for every row
        values = list(values)
        for i, defaults in presets.items():
            if values[i] is _MISSING:
                values[i] = defaults[name]
        columns[name] = values
    return columns


def _first(mask: np.ndarray) -> int:
    return int(np.argmax(mask))


def check_columns(cols: dict, n: int, *, label: str = "row", offset: int = 0) -> None:
    """Range and consistency checks of converted columns (SI arrays, string lists)."""
    where = lambda i: _where(label, int(i) + offset)  # noqa: E731
    for value in dict.fromkeys(cols["missile"]):
        if isinstance(value, str) and value.endswith(".toml"):
            try:
                missile_entry(value)  # a missile file: registered under its path
            except ValueError as exc:
                i = cols["missile"].index(value)
                raise CaseError(f"column 'missile', {where(i)}: {exc}") from None
    cat = catalogue()
    checks = (
        ("missile", sorted(cat)),
        ("formulation", list(FORMULATIONS)),
        ("cg_construction", list(CG_CONSTRUCTIONS)),
        ("wind_field", list(field_names())),
        ("profile", list(PROFILES)),
        ("ground_effect", list(GROUND_EFFECT_MODES)),
        ("height_rule", list(HEIGHT_RULES)),
    )
    for name, valid in checks:
        for value in dict.fromkeys(cols[name]):
            if value not in valid:
                i = cols[name].index(value)
                raise CaseError(
                    f"column {name!r}, {where(i)}: unknown {name} {_show(value)}; valid: {valid}"
                )
    for pair in dict.fromkeys(zip(cols["missile"], cols["regime"], strict=True)):
        missile, regime = pair
        cylinder = cat[missile]["shape"] == "cylinder"
        valid = sorted(cat[missile].get("aero") or {}) if cylinder else []
        if regime and regime not in valid:
            i = next(
                k
                for k, p in enumerate(zip(cols["missile"], cols["regime"], strict=True))
                if p == pair
            )
            allowed = (
                f"'' (missile default) or one of {valid}"
                if valid
                else "'' (no Reynolds regimes: leave it empty)"
            )
            raise CaseError(
                f"column 'regime', {where(i)}: {_show(regime)} not available for "
                f"{missile}; valid: {allowed}"
            )
    for pair in dict.fromkeys(zip(cols["missile"], cols["ground_effect"], strict=True)):
        if pair[1] == "on" and not supports_ground_effect(pair[0]):
            i = list(zip(cols["missile"], cols["ground_effect"], strict=True)).index(pair)
            raise CaseError(
                f"column 'ground_effect', {where(i)}: 'on' not available for missile "
                f"{pair[0]!r} (no ground-plane tables: the report's cylinders, plank and "
                "car have them); valid: 'off'"
            )
    bad = np.asarray([g == "on" for g in cols["ground_effect"]]) & (cols["dof"] == 3)
    if bad.any():
        raise CaseError(
            f"column 'ground_effect', {where(_first(bad))}: 'on' needs dof = 6 (the "
            "3-DOF point mass has a constant flight parameter); valid for dof = 3: 'off'"
        )
    dof = cols["dof"]
    bad = ~np.isin(dof, (3.0, 6.0))
    if bad.any():
        i = _first(bad)
        raise CaseError(f"column 'dof', {where(i)}: must be 3 or 6, got {float(dof[i]):g}")
    for field in FIELDS:
        if field.kind == "string" or field.name == "dof":
            continue
        v = cols[field.name]
        ok = in_range(field, v)
        if field.nan:
            ok |= np.isnan(v)
        if not ok.all():
            i = _first(~ok)
            raise CaseError(
                f"column {field.name!r}, {where(i)}: {v[i]} {field.unit} outside the "
                f"allowed range {range_text(field)}"
            )
    bad = ~(cols["roughness_length"] < cols["profile_height"])
    if bad.any():
        i = _first(bad)
        raise CaseError(
            f"columns 'roughness_length', 'profile_height', {where(i)}: z_0 = "
            f"{cols['roughness_length'][i]} m must be less than z_g = "
            f"{cols['profile_height'][i]} m (the log-law profile)"
        )
    need_fp = (dof == 3) & np.isnan(cols["flight_parameter"])
    if need_fp.any():
        raise CaseError(
            f"column 'flight_parameter', {where(_first(need_fp))}: required for "
            "dof = 3 (C_D A/m in m^2/kg)"
        )
    # the eddy-viscosity checks concern the report's field only
    report = np.asarray([w == "report" for w in cols["wind_field"]])
    bad = report & (cols["alpha"] >= cols["beta"])
    if bad.any():
        i = _first(bad)
        raise CaseError(
            f"columns 'alpha', 'beta', {where(i)}: alpha = {cols['alpha'][i]} m must "
            f"be less than beta = {cols['beta'][i]} m (the eddy viscosity must grow "
            "from the ground up, Section I-B)"
        )
    ratio = np.zeros(n)
    if report.any():
        ratio[report] = updraft_ratio(
            cols["r1"][report],
            cols["latitude"][report],
            cols["nu0"][report],
            cols["alpha"][report],
            cols["beta"][report],
        )
    bad = ~(ratio <= MAX_UPDRAFT_RATIO)
    if bad.any():
        i = _first(bad)
        raise CaseError(
            f"columns 'nu0', 'r1', 'latitude', 'alpha', 'beta', {where(i)}: the core updraft "
            f"aloft would be {ratio[i]:.3g} V_max = {ratio[i] * cols['vmax'][i]:.4g} m/s (eq. "
            f"II-3); allowed: at most {MAX_UPDRAFT_RATIO} V_max (tmjax.cases, 'Updraft rule': "
            "lower nu0 or raise r1)"
        )


def updraft_ratio(r1, latitude, nu0, alpha, beta) -> np.ndarray:
    """Core updraft aloft over V_max, 2 w_tilde(z -> infinity) of eq. II-3 (SI arrays).

    Evaluated with :func:`tmjax.wind_field.vertical_profile` at z = 1e6 m (w_tilde grows
    monotonically with z and is at its asymptote there); V_max cancels. Unique parameter
    sets are evaluated once.
    """
    params = np.stack(
        [
            np.broadcast_to(np.asarray(a, dtype=float), np.shape(r1))
            for a in (r1, latitude, nu0, alpha, beta)
        ],
        axis=-1,
    ).reshape(-1, 5)
    unique, inverse = np.unique(params, axis=0, return_inverse=True)
    size = max(8, 1 << (len(unique) - 1).bit_length())  # few array shapes: few compiles
    unique = np.concatenate([unique, np.repeat(unique[:1], size - len(unique), axis=0)])
    ratio = 2.0 * np.asarray(_core_updraft(jnp.asarray(unique)))
    return ratio[np.reshape(inverse, -1)].reshape(np.shape(r1))


@jax.jit
def _core_updraft(params):
    """w_tilde(z = 1e6 m) of eq. II-3 for rows (r1, latitude, nu0, alpha, beta), V_max = 1:
    compiled as one program (0.15 s on first use, where op-by-op evaluation compiled each
    operation: 0.76 s, measured on the 2-core machine)."""
    from .wind_field import Tornado, vertical_profile

    t = Tornado(
        vmax=1.0,
        r1=params[:, 0],
        latitude=params[:, 1],
        nu0=params[:, 2],
        alpha=params[:, 3],
        beta=params[:, 4],
    )
    return vertical_profile(jnp.full(params.shape[0], 1e6), t)
