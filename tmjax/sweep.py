"""Sweep specification files (TOML): a base case plus grids, zipped lists and random samples.

.. code-block:: toml

    name = "quickstart"
    [base]                      # any case field; quantities with units
    missile = "pipe12"
    vmax = "225 mph"
    [grid]                      # Cartesian product
    vmax = ["150 mph", "225 mph", "300 mph"]
    [zip]                       # lists of equal length, varied together
    z0 = ["10 ft", "40 ft"]
    pitch = ["0 deg", "45 deg"]
    [random]                    # seeded sampling
    n = 100
    seed = 1
    method = "lhs"              # uniform | lhs (Latin hypercube) ; per field: normal
    yaw = { low = "0 deg", high = "360 deg" }
    q0 = { mean = "0 rpm", std = "10 rpm", dist = "normal" }
    [placement]                 # storm centre from the release point (Section IV-B4)
    azimuth = "0 deg"           # or in [grid]/[zip]/[random] as "azimuth"
    distance = "0.0999 mi"

Combination: grid x zip x random (each present part multiplies the case count).

Placement (report Section IV-B4, Fig. 4-5): ``azimuth`` is the direction of the release
point as seen from the storm centre, measured from **south**, increasing
**counter-clockwise** (south -> east -> north -> west) for the report's east-moving storm;
azimuth 0 = release point due south of the centre (the report's "azimuth 0 deg"), so the
centre is at (x_tc0, y_tc0) = d (-sin az, cos az). Azimuth 90 deg puts the release point
due east of the centre, where the swirl blows north and the pipe (yaw 90, N-S axis) sees
the wind nearly along its axis — the report's speed minimum near 90 deg — and 180 deg due
north, where swirl and translation oppose (the report's minimum range near 180 deg).
"""

from __future__ import annotations

import hashlib
import itertools
import tomllib
from pathlib import Path

import numpy as np

from .cases import FIELD_BY_NAME, CaseError, normalise_cases
from .units import to_si

__all__ = ["SpecError", "load_spec", "expand_spec", "spec_hash"]

_SECTIONS = {"name", "description", "base", "grid", "zip", "random", "placement", "solver", "output"}
_PLACEMENT = ("azimuth", "distance")
_DIST_KEYS = {"uniform": ("low", "high"), "normal": ("mean", "std")}


class SpecError(ValueError):
    """A sweep spec is invalid (the message names the key)."""


def read_toml(path) -> dict:
    """Parse a TOML spec file; SpecError if it is missing or not valid TOML."""
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SpecError(f"spec file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: invalid TOML ({exc})") from None


def centre_from_placement(azimuth_deg, distance):
    """(x_tc0, y_tc0) [m] of the storm centre from the release point's azimuth [deg] and
    distance [m] (the convention of the module docstring): d (-sin az, cos az)."""
    az = np.deg2rad(azimuth_deg)
    return -distance * np.sin(az), distance * np.cos(az)


def placement_from_centre(xtc0, ytc0):
    """Inverse of :func:`centre_from_placement`: (azimuth [deg], distance [m])."""
    return np.degrees(np.arctan2(-xtc0, ytc0)), np.hypot(xtc0, ytc0)


def spec_hash(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


_OUTPUT_KEYS = ("path",)
_TABLES = ("base", "grid", "zip", "random", "placement", "solver", "output")


def _check_solver(solver: dict) -> None:
    """[solver]: keys are :class:`tmjax.solve.SolverSettings` fields; values it accepts."""
    import dataclasses

    from .solve import SolverSettings

    valid = sorted(f.name for f in dataclasses.fields(SolverSettings))
    for key in solver:
        if key not in valid:
            raise SpecError(f"[solver] {key!r}: unknown setting; valid: {valid}")
    try:
        SolverSettings(**solver)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"[solver]: {exc}") from None


def load_spec(path) -> dict:
    """Read and check the structure of a spec file (sections, [solver], [output]).

    The cases themselves are checked by :func:`expand_spec`. Raises SpecError (the
    message names the section and key).
    """
    spec = read_toml(path)
    unknown = set(spec) - _SECTIONS
    if unknown:
        raise SpecError(f"unknown key(s) {sorted(unknown)}; valid: {sorted(_SECTIONS)}")
    for key in _TABLES:
        if key in spec and not isinstance(spec[key], dict):
            raise SpecError(f"[{key}]: expected a table ([{key}] section), got {spec[key]!r}")
    for key in ("name", "description"):
        if key in spec and not isinstance(spec[key], str):
            raise SpecError(f"{key}: expected a string, got {spec[key]!r}")
    for key in spec.get("output", {}):
        if key not in _OUTPUT_KEYS:
            raise SpecError(f"[output] {key!r}: unknown key; valid: {list(_OUTPUT_KEYS)}")
    if "path" in spec.get("output", {}) and not isinstance(spec["output"]["path"], str):
        raise SpecError("[output] path: expected a string")
    _check_solver(spec.get("solver", {}))
    return spec


def _check_field(key, section):
    if key not in FIELD_BY_NAME and key not in _PLACEMENT:
        raise SpecError(f"[{section}] {key!r}: unknown case field; valid: {sorted(FIELD_BY_NAME) + list(_PLACEMENT)}")


def _si(key, value, section, *, check_range=True):
    if key in _PLACEMENT:
        try:
            v = to_si(value, "angle" if key == "azimuth" else "length", field=f"[{section}] {key}")
        except ValueError as exc:
            raise SpecError(str(exc)) from None
        if key == "distance" and not v >= 0:
            raise SpecError(f"[{section}] distance: {value!r} must not be negative")
        return v
    field = FIELD_BY_NAME[key]
    if field.kind == "string":
        return value
    if key == "dof":
        if value not in (3, 6, "3", "6"):
            raise SpecError(f"[{section}] dof: {value!r}; valid: [3, 6]")
        return int(value)
    try:
        v = to_si(value, field.kind, field=f"[{section}] {key}")
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    low_bad = v <= field.lo if field.lo_open else v < field.lo
    if check_range and (low_bad or v > field.hi or not np.isfinite(v)):  # tmjax.cases' rule, by section
        bracket = "(" if field.lo_open else "["
        raise SpecError(f"[{section}] {key}: {value!r} = {v:g} {field.unit} outside the allowed range "
                        f"{bracket}{field.lo}, {field.hi}] {field.unit}")
    return v


def _random_part(rnd: dict) -> list[dict]:
    n = rnd.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
        raise SpecError(f"[random] n: required positive integer, got {n!r}")
    seed = rnd.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f"[random] seed: expected a non-negative integer, got {seed!r}")
    method = rnd.get("method", "uniform")
    if method not in ("uniform", "lhs"):
        raise SpecError(f"[random] method: {method!r}; valid: ['uniform', 'lhs']")
    rng = np.random.default_rng(seed)
    fields = {k: v for k, v in rnd.items() if k not in ("n", "seed", "method")}
    cols = {}
    for k, v in sorted(fields.items()):
        _check_field(k, "random")
        if not isinstance(v, dict):
            raise SpecError(f"[random] {k}: expected a table like {{ low = ..., high = ... }}")
        dist = v.get("dist", "normal" if "mean" in v else "uniform")
        if dist in _DIST_KEYS:
            extra = set(v) - set(_DIST_KEYS[dist]) - {"dist"}
            if extra:
                raise SpecError(f"[random] {k}: unknown key(s) {sorted(extra)} for dist {dist!r}; "
                                f"valid: {sorted(_DIST_KEYS[dist]) + ['dist']}")
        if dist == "uniform":
            if "low" not in v or "high" not in v:
                raise SpecError(f"[random] {k}: uniform needs 'low' and 'high'")
            lo, hi = _si(k, v["low"], "random"), _si(k, v["high"], "random")
            if not hi > lo:
                raise SpecError(f"[random] {k}: high must exceed low")
            if method == "lhs":
                u = (rng.permutation(n) + rng.uniform(size=n)) / n
            else:
                u = rng.uniform(size=n)
            cols[k] = lo + (hi - lo) * u
        elif dist == "normal":
            if "mean" not in v or "std" not in v:
                raise SpecError(f"[random] {k}: normal needs 'mean' and 'std'")
            mean, std = _si(k, v["mean"], "random"), _si(k, v["std"], "random", check_range=False)
            if not std > 0:
                raise SpecError(f"[random] {k}: std must be positive")
            cols[k] = mean + std * rng.standard_normal(n)
        else:
            raise SpecError(f"[random] {k}: dist {dist!r}; valid: ['uniform', 'normal']")
    return [{k: float(c[i]) for k, c in cols.items()} for i in range(n)]


def expand_spec(spec: dict) -> list[dict]:
    """The list of case dicts (SI) described by ``spec``; validated (raises SpecError)."""
    base = dict(spec.get("base", {}))
    for k in base:
        _check_field(k, "base")
    base = {k: _si(k, v, "base") for k, v in base.items()}
    parts = []
    grid = spec.get("grid", {})
    if grid:
        keys = sorted(grid)
        for k in keys:
            _check_field(k, "grid")
            if not isinstance(grid[k], list) or not grid[k]:
                raise SpecError(f"[grid] {k}: expected a non-empty list")
        values = [[_si(k, v, "grid") for v in grid[k]] for k in keys]
        parts.append([dict(zip(keys, combo, strict=True)) for combo in itertools.product(*values)])
    zipped = spec.get("zip", {})
    if zipped:
        lengths = {k: len(v) if isinstance(v, list) else -1 for k, v in zipped.items()}
        if len(set(lengths.values())) != 1 or -1 in lengths.values():
            raise SpecError(f"[zip]: all entries must be lists of equal length, got {lengths}")
        for k in zipped:
            _check_field(k, "zip")
        n = next(iter(lengths.values()))
        parts.append([{k: _si(k, zipped[k][i], "zip") for k in zipped} for i in range(n)])
    if "random" in spec:
        parts.append(_random_part(spec["random"]))
    for k in spec.get("placement", {}):
        if k not in _PLACEMENT:
            raise SpecError(f"[placement] {k!r}: unknown key; valid: {list(_PLACEMENT)}")
    placement = {k: _si(k, v, "placement") for k, v in spec.get("placement", {}).items()}
    cases = []
    for combo in itertools.product(*parts) if parts else [()]:
        case = dict(base)
        case.update(placement)
        for piece in combo:
            case.update(piece)
        if "azimuth" in case or "distance" in case:
            az = case.pop("azimuth", 0.0)
            d = case.pop("distance") if "distance" in case else FIELD_BY_NAME["ytc0"].default
            x, y = centre_from_placement(az, d)
            case["xtc0"], case["ytc0"] = float(x), float(y)
        cases.append(case)
    try:
        normalise_cases(cases)
    except CaseError as exc:
        raise SpecError(f"case validation: {exc}") from None
    return cases
