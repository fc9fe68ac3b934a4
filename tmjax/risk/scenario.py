"""Risk scenarios (TOML): the tornado hazard, the object inventory, the targets, and the
sampling of tornado x object x release.

.. code-block:: toml

    name = "small-plant"
    seed = 1
    [hazard]
    occurrence_rate = "1e-4 /km^2/yr"   # tornadoes per unit area and year (lambda)
    path_length = "8 km"                # mean path length L
    offset_half_width = "700 m"         # tracks sampled with offsets in [-W, W]
    wind_field = "report"               # report | rankine | uniform | rg1.76-* | registered
    r1 = { low = "50 m", high = "150 m" }
    translation_speed = { low = "5 m/s", high = "25 m/s" }
    heading = { low = "0 deg", high = "360 deg" }
    case = { latitude = "35 deg" }      # fixed tornado case columns (tmjax.cases)
    [hazard.intensity]                  # P(V_max > v | a tornado), piecewise linear
    vmax = ["40 m/s", "70 m/s", "100 m/s", "130 m/s"]
    exceedance = [1.0, 0.2, 0.02, 0.0]

    [[inventory]]
    zone = "laydown"
    missile = "pipe6"                   # catalogue key or a registered user missile
    count = 20                          # objects of this kind in the zone
    x = ["150 m", "250 m"]              # zone rectangle, site coordinates
    y = ["-40 m", "40 m"]
    release_radius = 1.0                # released when the centre comes within k r1
    case = { regime = "supercritical" } # fixed case columns of these objects
    [inventory.release]                 # release height, attitude and velocity
    z0 = { low = "0.5 m", high = "3 m" }
    yaw = { low = "0 deg", high = "360 deg" }

    [[inventory]]
    zone = "parking"
    missile = "car"
    count = 40
    x = ["-200 m", "-100 m"]
    y = ["0 m", "60 m"]
    at_rest = true                      # lying on the ground: the lift-off model (tmjax.liftoff)
    case = { friction = 0.5, t_max = "40 s" }
    [inventory.release]                 # at rest: the attitude only (no z0, no velocities)
    yaw = { low = "0 deg", high = "360 deg" }

    [targets]                           # the plant layout (tmjax.risk.targets)
    layout = "plant.toml"               # a file relative to this spec, or inline tables:
    # [[targets.box]] ...
    [solver]                            # SolverSettings (as a sweep spec's [solver])
    dtmax = 0.02
    [montecarlo]
    samples_per_round = 2048            # samples of tornado x object per round
    max_rounds = 8
    rel_error = 0.1                     # stop when the standard error / estimate <= this
    monitor = "reactor"                 # target whose estimate the stopping rule watches
    allocation = "proportional"         # proportional | equal | neyman (samples per stratum)
    offset_sampling = "uniform"         # uniform | importance (path offset; docs/risk.md)
    contact = "reference_point"         # reference_point | body_bound (targets inflated)

Distributions (any value above that varies): a quantity (fixed), ``{ low, high }``
(uniform), or ``{ values = [...], weights = [...] }`` (discrete; weights normalised).

**The model** (decisions, docs/risk.md; after TORMIS, EPRI NP-2005 (Twisdale et al.,
1981) and NBSIR 80-2117 (Simiu & Cordes, 1980)):

* *Tornado tracks* are straight lines with a heading h and a perpendicular offset d from
  the site origin. Tornadoes touch down at the rate lambda per unit area and year with a
  mean path length L, so tracks whose offset lies in [d, d + dd] occur lambda L dd times
  a year, whatever h: the annual number of tracks with |d| <= W ("strikes") is
  lambda L 2W. W must cover every object that can be released (checked).
* *Intensity*: V_max from the exceedance table, conditional on a tornado; between nodes
  the exceedance is linear, i.e. V_max uniform within each interval. The intervals are the
  intensity strata. For the ``uniform`` wind field (no vortex) the wind is V_max along the
  heading, so that the intensity is the wind speed (the translation speed is unused).
* *Release* (injection): an object at lateral distance s from the track is released when
  the storm centre first comes within k r1 of it (k = ``release_radius``), at rest unless
  ``[inventory.release]`` says otherwise; objects with |s| >= k r1 are not released (they
  contribute zero hits and are not flown). k = 1 places the release as the report's base
  case (release point at r ~ r1, Section IV-B4).
* *Objects*: each tornado acts on every object. The expected number of hits of a target
  per strike is E[H] = sum over inventory entries e of N_e P(one object of e, at a random
  point of its zone, hits): one object is sampled per Monte Carlo sample, which estimates
  E[H] without bias; P(at least one hit per strike) <= E[H] (equal to first order for
  rare hits). The annual hit frequency is lambda L 2W E[H].
* *Offset sampling* (``montecarlo.offset_sampling``): ``uniform`` (default) draws d
  uniformly in [-W, W]; ``importance`` draws it, given the sample's object position p,
  heading, r1 and k, uniformly over the offsets that release that object,
  |p.n - d| < k r1, and weights the sample by the likelihood ratio
  f(d)/g(d) = (1/2W) / (1/(2 k r1)) = k r1 / W (column ``offset_weight``); every such
  sample is released. Unbiased because the hits vanish outside that window (docs/risk.md,
  "Importance sampling of the path offset").
* *Contact* (``montecarlo.contact``): ``reference_point`` (default) ends a flight at the
  first contact of the body reference point O with a target (hits of small targets by the
  body's extent are missed: a lower bound); ``body_bound`` inflates every target by the
  sample's body bounding radius R (:func:`body_radius`; column ``target_margin``), so that
  O's contact with an inflated target comes no later than any contact of the body: an upper
  bound (docs/risk.md, "Body extent: the upper bound").
* *Objects at rest* (``at_rest = true`` in an inventory entry): the objects lie on the
  ground. A released sample (same release rule: the storm centre k r1 away) first runs the
  on-ground phase of :func:`tmjax.liftoff.liftoff` (6-DOF body on the ground under its
  loads, the ground reaction and friction; ground effect on unless the entry's case says
  off) for up to the case's ``t_max``; an object that does not lift is not flown and
  counts as no hit; one that lifts flies from its lift-off state (position, velocity,
  attitude, rates, the storm where it is at lift-off) to its first target or the ground.
  ``[inventory.release]`` then gives the attitude only (``yaw``, ``pitch``, ``roll``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..cases import FIELD_BY_NAME, CaseError, normalise_cases
from ..fields import field_names
from ..missiles import catalogue
from ..sweep import SpecError, read_toml
from ..units import UnitError, _show, to_si
from .targets import Layout, TargetError, layout_from_dict, load_layout

__all__ = [
    "ScenarioError",
    "Dist",
    "Scenario",
    "load_scenario",
    "scenario_from_dict",
    "RANDOM_COLUMNS",
    "RELEASE_FIELDS",
]


class ScenarioError(ValueError):
    """A risk scenario is invalid (the message names the key and the allowed range)."""


#: Release columns an inventory entry may distribute: kind, allowed range, default.
RELEASE_FIELDS = {
    "z0": ("length", (0.0, 1000.0, True), None),
    "yaw": ("angle", (-360.0, 360.0, False), 0.0),
    "pitch": ("angle", (-360.0, 360.0, False), 0.0),
    "roll": ("angle", (-360.0, 360.0, False), 0.0),
    "u0": ("speed", (-300.0, 300.0, False), 0.0),
    "v0": ("speed", (-300.0, 300.0, False), 0.0),
    "w0": ("speed", (-300.0, 300.0, False), 0.0),
    "p0": ("rate", (-200.0, 200.0, False), 0.0),
    "q0": ("rate", (-200.0, 200.0, False), 0.0),
    "r0": ("rate", (-200.0, 200.0, False), 0.0),
}
#: One uniform column per random quantity of a sample (fixed order: a sample's draws do not
#: depend on which quantities vary).
RANDOM_COLUMNS = (
    "vmax",
    "r1",
    "translation_speed",
    "heading",
    "offset",
    "x",
    "y",
    "release_radius",
    *RELEASE_FIELDS,
)
#: Allocations of a round's samples to the strata (tmjax.risk.montecarlo)
ALLOCATIONS = ("proportional", "equal", "neyman")
#: Samplings of the path offset d: uniform in [-W, W] (f), or the importance proposal g,
#: uniform over the offsets that release the sampled object (module docstring)
OFFSET_SAMPLINGS = ("uniform", "importance")
#: Contacts with the targets: of the body reference point, or of it with every target
#: inflated by the body's bounding radius (module docstring)
CONTACTS = ("reference_point", "body_bound")
#: samples per counter-based random block
RANDOM_BLOCK = 4096
_TOP = {"name", "description", "seed", "hazard", "inventory", "targets", "solver", "montecarlo"}
_HAZARD = {
    "occurrence_rate",
    "path_length",
    "offset_half_width",
    "wind_field",
    "intensity",
    "r1",
    "translation_speed",
    "heading",
    "case",
}
_ENTRY = {"zone", "missile", "count", "x", "y", "release_radius", "release", "case", "at_rest"}
#: Release keys of an entry at rest (the attitude on the ground; tmjax.liftoff ignores the rest)
AT_REST_RELEASE = ("yaw", "pitch", "roll")
#: z0 [m] of the case rows of objects at rest: a placeholder inside tmjax.cases' range, which
#: tmjax.liftoff replaces by the body's resting height (the footprint check tests the resting
#: place at this height)
AT_REST_Z0 = 0.01
_MC = {
    "samples_per_round": (1, 10_000_000, 1024),
    "max_rounds": (1, 100_000, 8),
    "min_hits": (0, 10**9, 10),
}
#: case columns a scenario sets itself (never in a ``case`` table)
_SET_BY_SCENARIO = {
    "vmax",
    "r1",
    "utc",
    "vtc",
    "xtc0",
    "ytc0",
    "missile",
    "wind_field",
    *RELEASE_FIELDS,
}
#: Allowed occurrence rates [1/(m^2 yr)]: (0, 1 per km^2 and year] (the highest US state
#: averages are ~1e-3 per km^2 and year).
RATE_RANGE = (0.0, 1e-6)
_YEAR = to_si("1 yr", "time")


@dataclass(frozen=True)
class Dist:
    """A distribution of one quantity (SI): ``fixed`` (value), ``uniform`` (low, high) or
    ``discrete`` (values, cumulative weights). ``sample(u)`` maps uniforms in [0, 1)."""

    kind: str
    values: tuple
    cumulative: tuple = ()

    def sample(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        if self.kind == "fixed":
            return np.full(u.shape, self.values[0])
        if self.kind == "uniform":
            lo, hi = self.values
            return lo + (hi - lo) * u
        idx = np.searchsorted(np.asarray(self.cumulative), u, side="right")
        return np.asarray(self.values)[np.minimum(idx, len(self.values) - 1)]

    @property
    def low(self) -> float:
        return min(self.values)

    @property
    def high(self) -> float:
        return max(self.values)


def _q(value, kind: str, where: str, rng=None) -> float:
    try:
        v = to_si(value, kind, field=where)
    except UnitError as exc:
        raise ScenarioError(str(exc)) from None
    if rng is not None:
        lo, hi, lo_open = rng
        if not ((v > lo if lo_open else v >= lo) and v <= hi):
            unit = _unit(kind)
            raise ScenarioError(
                f"{where}: {_show(value)} = {v:g} {unit} outside the allowed range "
                f"{'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}"
            )
    return v


def _unit(kind: str) -> str:
    return {
        "length": "m",
        "angle": "deg",
        "speed": "m/s",
        "rate": "rad/s",
        "time": "s",
        "dimensionless": "-",
    }.get(kind, "")


def parse_dist(value, kind: str, where: str, rng) -> Dist:
    """A :class:`Dist` from a quantity, ``{low, high}`` or ``{values, weights}``."""
    if isinstance(value, dict):
        keys = set(value)
        if keys == {"low", "high"}:
            lo, hi = (_q(value[k], kind, f"{where}.{k}", rng) for k in ("low", "high"))
            if not lo <= hi:
                raise ScenarioError(
                    f"{where}: low = {lo:g} must not exceed high = {hi:g} {_unit(kind)}"
                )
            return Dist("uniform", (lo, hi))
        if keys == {"values", "weights"}:
            vals, w = value["values"], value["weights"]
            if (
                not isinstance(vals, list)
                or not isinstance(w, list)
                or not vals
                or len(vals) != len(w)
            ):
                raise ScenarioError(
                    f"{where}: values and weights must be lists of the same, non-zero length"
                )
            vals = tuple(_q(v, kind, f"{where}.values[{i}]", rng) for i, v in enumerate(vals))
            try:
                w = np.asarray(w, dtype=float)
            except (TypeError, ValueError):
                raise ScenarioError(
                    f"{where}.weights: numbers expected, got {_show(value['weights'])}"
                ) from None
            if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
                raise ScenarioError(f"{where}.weights: must be finite, >= 0 and not all 0")
            return Dist("discrete", vals, tuple(np.cumsum(w) / w.sum()))
        raise ScenarioError(
            f"{where}: a distribution is {{ low, high }} or {{ values, weights }}; "
            f"got keys {sorted(keys)}"
        )
    return Dist("fixed", (_q(value, kind, where, rng),))


_RATE = re.compile(
    r"^\s*([0-9]+(?:\.[0-9]*)?(?:[eE][-+]?[0-9]{1,3})?)\s*/\s*([A-Za-z_]+(?:\s*(?:\^|\*\*)\s*2)?)"
    r"\s*/\s*([A-Za-z_]+)\s*$"
)


def parse_rate(value, where: str) -> float:
    """An occurrence rate per area and time, ``"N / <area unit> / <time unit>"`` (e.g.
    ``"1e-4 /km^2/yr"``; ``mi^2``, ``year`` ...), to 1/(m^2 s)... returned per m^2 per year."""
    if not isinstance(value, str) or len(value) > 64:
        raise ScenarioError(
            f'{where}: expected a string such as "1e-4 /km^2/yr", got {_show(value)}'
        )
    m = _RATE.match(value)
    if not m:
        raise ScenarioError(
            f'{where}: {_show(value)} is not of the form "N / <area> / <time>" '
            '(e.g. "1e-4 /km^2/yr")'
        )
    number = float(m.group(1))
    area = _q("1 " + m.group(2).replace(" ", ""), "area", f"{where} (area unit)")
    time = _q("1 " + m.group(3), "time", f"{where} (time unit)")
    rate = number / area * (_YEAR / time)
    if not RATE_RANGE[0] < rate <= RATE_RANGE[1]:
        raise ScenarioError(
            f"{where}: {value!r} = {rate * 1e6:.4g} per km^2 and year outside the "
            f"allowed range (0, {RATE_RANGE[1] * 1e6:g}] per km^2 and year"
        )
    return rate


@dataclass(frozen=True)
class Entry:
    """One inventory entry: ``count`` objects of ``missile`` in a zone rectangle."""

    zone: str
    missile: str
    count: float
    x: tuple
    y: tuple
    release_radius: Dist
    release: dict
    case: dict = field(default_factory=dict)
    # repr=False: the default leaves the run's spec hash (tmjax.risk.montecarlo) as before
    at_rest: bool = field(default=False, repr=False)

    @property
    def label(self) -> str:
        return f"{self.zone}/{self.missile}"


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (SI): the hazard, the inventory, the layout, settings."""

    name: str
    seed: int
    occurrence_rate: float  # [1/(m^2 yr)]
    path_length: float  # [m]
    offset_half_width: float  # [m]
    wind_field: str
    intensity_vmax: tuple  # nodes [m/s]
    intensity_exceedance: tuple
    r1: Dist
    translation_speed: Dist
    heading: Dist
    hazard_case: dict
    inventory: tuple
    layout: Layout
    solver: dict
    samples_per_round: int
    max_rounds: int
    rel_error: float
    min_hits: int
    monitor: str | None
    allocation: str
    # repr=False: the default leaves the run's spec hash (tmjax.risk.montecarlo) as before
    offset_sampling: str = field(default="uniform", repr=False)
    contact: str = field(default="reference_point", repr=False)

    @property
    def strike_rate(self) -> float:
        """Tracks a year with |offset| <= W: lambda L 2W [1/yr]."""
        return self.occurrence_rate * self.path_length * 2.0 * self.offset_half_width

    def offset_weight_bound(self, strata: pd.DataFrame) -> np.ndarray:
        """Per stratum, the largest likelihood ratio a sample can carry (1 for uniform
        sampling; max(k) max(r1) / W for importance sampling of the offset): the scale of the
        zero-hit bound (tmjax.risk.montecarlo.estimate)."""
        if self.offset_sampling == "uniform":
            return np.ones(len(strata))
        return np.asarray(
            [
                self.inventory[int(e)].release_radius.high * self.r1.high / self.offset_half_width
                for e in strata["entry"]
            ]
        )

    @property
    def intensity_probabilities(self) -> np.ndarray:
        e = np.asarray(self.intensity_exceedance)
        return e[:-1] - e[1:]

    def strata(self) -> pd.DataFrame:
        """One row per stratum (intensity interval x inventory entry) with P > 0: its
        weight (expected objects of the entry per strike in that class = P_i N_e)."""
        rows = []
        for i, p in enumerate(self.intensity_probabilities):
            if p <= 0.0:
                continue
            for e, entry in enumerate(self.inventory):
                rows.append(
                    {
                        "stratum": len(rows),
                        "intensity": i,
                        "entry": e,
                        "zone": entry.zone,
                        "missile": entry.missile,
                        "vmax_low": self.intensity_vmax[i],
                        "vmax_high": self.intensity_vmax[i + 1],
                        "probability": p,
                        "count": entry.count,
                        "weight": p * entry.count,
                    }
                )
        return pd.DataFrame(rows)

    def allocation_of(self, strata: pd.DataFrame, n: int, share=None) -> np.ndarray:
        """Samples per stratum in a round of n: proportional to ``share`` (default: the
        weights, or equal shares for ``allocation = "equal"``); at least one each
        (largest-remainder rounding, deterministic)."""
        if share is None:
            share = (
                np.ones(len(strata))
                if self.allocation == "equal"
                else strata["weight"].to_numpy(float)
            )
        share = np.asarray(share, dtype=float)
        share = share / share.sum()
        k = len(strata)
        # one each, the other n - k by share: floors, then the largest remainders (sum n)
        quota = share * max(n - k, 0)
        base = 1 + np.floor(quota).astype(int)
        rest = max(n, k) - int(base.sum())
        base[np.argsort(-(quota - np.floor(quota)), kind="stable")[:rest]] += 1
        return base


def _int(value, where, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ScenarioError(f"{where}: {_show(value)}; must be an integer in [{lo}, {hi}]")
    return value


def _zone_range(value, where):
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(f"{where}: expected [low, high] (two lengths), got {_show(value)}")
    lo, hi = (_q(v, "length", f"{where}[{i}]", (-1e5, 1e5, False)) for i, v in enumerate(value))
    if not lo < hi:
        raise ScenarioError(f"{where}: {lo:g} m must be less than {hi:g} m")
    return lo, hi


def _fixed_case(raw, where, forbidden) -> dict:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: expected a table of case columns, got {_show(raw)}")
    bad = sorted(k for k in raw if k not in FIELD_BY_NAME)
    if bad:
        raise ScenarioError(f"{where}: unknown case column(s) {bad}; valid: see tmjax.cases")
    clash = sorted(set(raw) & forbidden)
    if clash:
        raise ScenarioError(f"{where}: {clash} are set by the scenario itself, not here")
    return dict(raw)


def _entry(raw, i: int) -> Entry:
    where = f"inventory[{i}]"
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: expected a table ([[inventory]])")
    unknown = sorted(set(raw) - _ENTRY)
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {unknown}; valid: {sorted(_ENTRY)}")
    for k in ("zone", "missile", "count", "x", "y"):
        if k not in raw:
            raise ScenarioError(f"{where}: missing key {k!r}")
    zone = raw["zone"]
    if not isinstance(zone, str) or not zone.strip():
        raise ScenarioError(f"{where}.zone: {_show(zone)}; a non-empty string")
    where = f"inventory[{i}] ({zone})"
    missile = raw["missile"]
    cat = catalogue()
    if not isinstance(missile, str) or missile not in cat:
        raise ScenarioError(f"{where}.missile: {_show(missile)}; valid: {sorted(cat)}")
    count = raw["count"]
    if isinstance(count, bool) or not isinstance(count, int | float) or not 0 < count <= 1e7:
        raise ScenarioError(f"{where}.count: {_show(count)}; must be a number in (0, 1e7]")
    release = raw.get("release", {})
    if not isinstance(release, dict):
        raise ScenarioError(f"{where}.release: expected a table")
    at_rest = raw.get("at_rest", False)
    if not isinstance(at_rest, bool):
        raise ScenarioError(f"{where}.at_rest: {_show(at_rest)}; valid: true, false")
    bad = sorted(set(release) - set(RELEASE_FIELDS))
    if bad:
        raise ScenarioError(f"{where}.release: unknown key(s) {bad}; valid: {list(RELEASE_FIELDS)}")
    if at_rest:
        bad = sorted(set(release) - set(AT_REST_RELEASE))
        if bad:
            raise ScenarioError(
                f"{where}.release: {bad} not allowed with at_rest = true (an object at rest "
                f"lies on the ground with zero velocity); valid: {list(AT_REST_RELEASE)}"
            )
        release = {**release, "z0": AT_REST_Z0}
    if "z0" not in release:
        raise ScenarioError(f"{where}.release: missing key 'z0' (release height)")
    dists = {}
    for k, (kind, rng, default) in RELEASE_FIELDS.items():
        dists[k] = parse_dist(release.get(k, default), kind, f"{where}.release.{k}", rng)
    return Entry(
        zone=zone,
        missile=missile,
        count=float(count),
        x=_zone_range(raw["x"], f"{where}.x"),
        y=_zone_range(raw["y"], f"{where}.y"),
        release_radius=parse_dist(
            raw.get("release_radius", 1.0),
            "dimensionless",
            f"{where}.release_radius",
            (0.0, 10.0, True),
        ),
        release=dists,
        case=_fixed_case(raw.get("case", {}), f"{where}.case", _SET_BY_SCENARIO),
        at_rest=at_rest,
    )


def _intensity(raw) -> tuple:
    where = "hazard.intensity"
    if not isinstance(raw, dict) or set(raw) != {"vmax", "exceedance"}:
        raise ScenarioError(f"{where}: expected a table with 'vmax' and 'exceedance' lists")
    v, e = raw["vmax"], raw["exceedance"]
    if not isinstance(v, list) or not isinstance(e, list) or len(v) != len(e) or len(v) < 2:
        raise ScenarioError(f"{where}: vmax and exceedance must be lists of equal length >= 2")
    vmax = tuple(_q(x, "speed", f"{where}.vmax[{i}]", (0.0, 150.0, True)) for i, x in enumerate(v))
    if any(b <= a for a, b in zip(vmax, vmax[1:], strict=False)):
        raise ScenarioError(f"{where}.vmax: must increase strictly")
    exc = []
    for i, x in enumerate(e):
        if isinstance(x, bool) or not isinstance(x, int | float) or not 0.0 <= x <= 1.0:
            raise ScenarioError(f"{where}.exceedance[{i}]: {_show(x)}; must be a number in [0, 1]")
        exc.append(float(x))
    if exc[0] != 1.0 or exc[-1] != 0.0 or any(b > a for a, b in zip(exc, exc[1:], strict=False)):
        raise ScenarioError(
            f"{where}.exceedance: must start at 1 (P(V_max > {vmax[0]:g} m/s) = 1), "
            "end at 0 and never increase"
        )
    return vmax, tuple(exc)


def scenario_from_dict(raw: dict, *, base_dir=None) -> Scenario:
    """Validate a parsed scenario (module docstring); every error names its key."""
    if not isinstance(raw, dict):
        raise ScenarioError("scenario: expected a table")
    unknown = sorted(set(raw) - _TOP)
    if unknown:
        raise ScenarioError(f"unknown section(s)/key(s) {unknown}; valid: {sorted(_TOP)}")
    for k in ("hazard", "inventory", "targets"):
        if k not in raw:
            raise ScenarioError(f"missing section [{k}]")
    seed = _int(raw.get("seed", 0), "seed", 0, 2**63 - 1)
    hz = raw["hazard"]
    if not isinstance(hz, dict):
        raise ScenarioError("[hazard]: expected a table")
    unknown = sorted(set(hz) - _HAZARD)
    if unknown:
        raise ScenarioError(f"hazard: unknown key(s) {unknown}; valid: {sorted(_HAZARD)}")
    for k in ("occurrence_rate", "path_length", "offset_half_width", "intensity", "r1"):
        if k not in hz:
            raise ScenarioError(f"hazard: missing key {k!r}")
    wind = hz.get("wind_field", "report")
    if wind not in field_names():
        raise ScenarioError(f"hazard.wind_field: {_show(wind)}; valid: {list(field_names())}")
    vmax, exc = _intensity(hz["intensity"])
    r1f = FIELD_BY_NAME["r1"]
    inventory = raw["inventory"]
    if not isinstance(inventory, list) or not inventory:
        raise ScenarioError("inventory: expected at least one [[inventory]] entry")
    entries = tuple(_entry(e, i) for i, e in enumerate(inventory))
    targets = raw["targets"]
    try:
        if isinstance(targets, dict) and "layout" in targets:
            if set(targets) != {"layout"}:
                raise ScenarioError(
                    'targets: give either layout = "file.toml" or inline '
                    "[[targets.box]] / [[targets.cylinder]] tables, not both"
                )
            path = Path(base_dir or ".") / str(targets["layout"])
            layout = load_layout(path)
        else:
            layout = layout_from_dict(targets, where="targets")
    except TargetError as exc:
        raise ScenarioError(f"targets: {exc}") from None
    solver = raw.get("solver", {})
    if not isinstance(solver, dict):
        raise ScenarioError("[solver]: expected a table")
    from ..solver.settings import SolverSettings

    try:
        SolverSettings(**solver)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"solver: {exc}") from None
    mc = raw.get("montecarlo", {})
    if not isinstance(mc, dict):
        raise ScenarioError("[montecarlo]: expected a table")
    named = {"rel_error", "monitor", "allocation", "offset_sampling", "contact"}
    unknown = sorted(set(mc) - set(_MC) - named)
    if unknown:
        raise ScenarioError(
            f"montecarlo: unknown key(s) {unknown}; valid: {sorted(set(_MC) | named)}"
        )
    ints = {k: _int(mc.get(k, d), f"montecarlo.{k}", lo, hi) for k, (lo, hi, d) in _MC.items()}
    rel = mc.get("rel_error", 0.1)
    if isinstance(rel, bool) or not isinstance(rel, int | float) or not 0.0 < rel <= 1.0:
        raise ScenarioError(f"montecarlo.rel_error: {_show(rel)}; must be a number in (0, 1]")
    monitor = mc.get("monitor")
    if monitor is not None and monitor not in layout.names:
        raise ScenarioError(f"montecarlo.monitor: {_show(monitor)}; valid: {layout.names}")
    allocation = mc.get("allocation", "proportional")
    if allocation not in ALLOCATIONS:
        raise ScenarioError(
            f"montecarlo.allocation: {_show(allocation)}; valid: {list(ALLOCATIONS)}"
        )
    offset_sampling = mc.get("offset_sampling", "uniform")
    if offset_sampling not in OFFSET_SAMPLINGS:
        raise ScenarioError(
            f"montecarlo.offset_sampling: {_show(offset_sampling)}; valid: {list(OFFSET_SAMPLINGS)}"
        )
    contact = mc.get("contact", "reference_point")
    if contact not in CONTACTS:
        raise ScenarioError(f"montecarlo.contact: {_show(contact)}; valid: {list(CONTACTS)}")
    scenario = Scenario(
        name=str(raw.get("name", "scenario")),
        seed=seed,
        occurrence_rate=parse_rate(hz["occurrence_rate"], "hazard.occurrence_rate"),
        path_length=_q(hz["path_length"], "length", "hazard.path_length", (0.0, 1e6, True)),
        offset_half_width=_q(
            hz["offset_half_width"], "length", "hazard.offset_half_width", (0.0, 1e5, True)
        ),
        wind_field=wind,
        intensity_vmax=vmax,
        intensity_exceedance=exc,
        r1=parse_dist(hz["r1"], "length", "hazard.r1", (r1f.lo, r1f.hi, False)),
        translation_speed=parse_dist(
            hz.get("translation_speed", 0.0),
            "speed",
            "hazard.translation_speed",
            (0.0, 50.0, False),
        ),
        heading=parse_dist(
            hz.get("heading", {"low": 0.0, "high": 360.0}),
            "angle",
            "hazard.heading",
            (-360.0, 360.0, False),
        ),
        hazard_case=_fixed_case(hz.get("case", {}), "hazard.case", _SET_BY_SCENARIO),
        inventory=entries,
        layout=layout,
        solver=dict(solver),
        samples_per_round=ints["samples_per_round"],
        max_rounds=ints["max_rounds"],
        rel_error=float(rel),
        min_hits=ints["min_hits"],
        monitor=monitor,
        allocation=allocation,
        offset_sampling=offset_sampling,
        contact=contact,
    )
    _check_coverage(scenario)
    check_cases(scenario)
    return scenario


def _check_coverage(s: Scenario) -> None:
    """W must cover every release: an object at p is released only if |p.n - d| < k r1, so
    tracks with |d| > max|p| + max(k) max(r1) release nothing."""
    for e in s.inventory:
        reach = max(math.hypot(x, y) for x in e.x for y in e.y) + e.release_radius.high * s.r1.high
        if reach > s.offset_half_width:
            raise ScenarioError(
                f"hazard.offset_half_width: {s.offset_half_width:g} m does not cover inventory "
                f"zone {e.zone!r} (farthest corner + release_radius x r1 = {reach:.6g} m): "
                "tracks beyond W would release objects that are never sampled; "
                f"allowed: >= {reach:.6g} m"
            )


def load_scenario(path) -> Scenario:
    """Read and validate a scenario TOML file (module docstring)."""
    path = Path(path)
    try:  # the sweep specs' reader: refuses FIFOs, oversized, binary and invalid files
        raw = read_toml(path)
    except SpecError as exc:
        raise ScenarioError(str(exc)) from None
    return scenario_from_dict(raw, base_dir=path.parent)


# -- sampling ---------------------------------------------------------------------------------
def uniforms(seed: int, stratum: int, start: int, stop: int) -> np.ndarray:
    """(stop - start, len(RANDOM_COLUMNS)) uniforms of samples start..stop-1 of a stratum:
    counter-based (block j // RANDOM_BLOCK of a PCG64 stream seeded by (seed, stratum,
    block)), so sample j is the same whichever round or chunk asks for it."""
    out = []
    for block in range(start // RANDOM_BLOCK, -(-stop // RANDOM_BLOCK)):
        u = np.random.default_rng([seed, stratum, block]).random(
            (RANDOM_BLOCK, len(RANDOM_COLUMNS))
        )
        lo, hi = max(start, block * RANDOM_BLOCK), min(stop, (block + 1) * RANDOM_BLOCK)
        out.append(u[lo - block * RANDOM_BLOCK : hi - block * RANDOM_BLOCK])
    return np.concatenate(out) if out else np.zeros((0, len(RANDOM_COLUMNS)))


def sample_stratum(s: Scenario, stratum: pd.Series, start: int, stop: int, u=None) -> pd.DataFrame:
    """Samples start..stop-1 of one stratum: tornado, object position and release, with
    the case columns of the released ones (module docstring, "The model"). ``u``: the
    uniforms to use instead of the stream's (the distributions' extremes in checks)."""
    if u is None:
        u = uniforms(s.seed, int(stratum["stratum"]), start, stop)
    u = dict(zip(RANDOM_COLUMNS, u.T, strict=True))
    entry = s.inventory[int(stratum["entry"])]
    n = stop - start
    vmax = stratum["vmax_low"] + (stratum["vmax_high"] - stratum["vmax_low"]) * u["vmax"]
    r1 = s.r1.sample(u["r1"])
    speed = s.translation_speed.sample(u["translation_speed"])
    h = np.radians(s.heading.sample(u["heading"]))
    px = entry.x[0] + (entry.x[1] - entry.x[0]) * u["x"]
    py = entry.y[0] + (entry.y[1] - entry.y[0]) * u["y"]
    k = entry.release_radius.sample(u["release_radius"])
    ex, ey, nx, ny = np.cos(h), np.sin(h), -np.sin(h), np.cos(h)
    along = px * ex + py * ey
    radius = k * r1
    if s.offset_sampling == "uniform":
        d = s.offset_half_width * (2.0 * u["offset"] - 1.0)
        lateral = px * nx + py * ny - d  # object's distance left of the track
    else:  # importance: the offsets that release this object, likelihood ratio k r1 / W
        lateral = radius * (2.0 * u["offset"] - 1.0)
        d = px * nx + py * ny - lateral
        weight = radius / s.offset_half_width
    released = np.abs(lateral) < radius
    lead = np.sqrt(np.maximum(radius**2 - lateral**2, 0.0))  # centre this far up-track
    cx, cy = d * nx + (along - lead) * ex, d * ny + (along - lead) * ey
    frame = pd.DataFrame(
        {
            "stratum": int(stratum["stratum"]),
            "sample": np.arange(start, stop),
            "released": released,
            "vmax": vmax,
            "r1": r1,
            "translation_speed": speed,
            "heading": np.degrees(h),
            "offset": d,
            "site_x": px,
            "site_y": py,
            "release_radius": k,
            "lateral": lateral,
        }
    )
    if s.offset_sampling != "uniform":
        frame["offset_weight"] = weight
    if s.contact == "body_bound":
        frame["target_margin"] = body_radius(entry.missile)
    if s.wind_field == "uniform":  # the intensity is the wind speed (module docstring)
        frame["utc"], frame["vtc"] = vmax * ex, vmax * ey
    else:
        frame["utc"], frame["vtc"] = speed * ex, speed * ey
    frame["xtc0"], frame["ytc0"] = cx - px, cy - py
    for name, dist in entry.release.items():
        frame[name] = dist.sample(u[name])
    frame["missile"] = entry.missile
    frame["wind_field"] = s.wind_field
    case = {**s.hazard_case, **entry.case}
    if entry.at_rest:  # tmjax.liftoff's default (docs/ground_effect.md)
        case = {"ground_effect": "on", **case}
    for name, value in case.items():
        frame[name] = [value] * n
    if any(e.at_rest for e in s.inventory):
        frame["at_rest"] = entry.at_rest
    return frame


def body_radius(missile: str) -> float:
    """Bounding radius R [m] of a catalogue (or registered) missile about its body origin O,
    the reference point: half the diagonal of the shape's bounding box, centred on O
    (tmjax.missiles: the parts and the shape are placed about the body origin; the CG offset
    moves the CG, not O). Cylinder: sqrt((L/2)^2 + (d/2)^2); plank, car (box L x w x t):
    sqrt(L^2 + w^2 + t^2) / 2; sphere: d / 2. Every point of the body lies within R of O."""
    from ..missiles import missile_entry

    e = missile_entry(missile)
    dim = {k: to_si(e[k], "length") for k in ("length", "diameter", "width", "thickness") if k in e}
    if e["shape"] == "sphere":
        return 0.5 * dim["diameter"]
    if e["shape"] == "cylinder":
        return math.hypot(0.5 * dim["length"], 0.5 * dim["diameter"])
    return 0.5 * math.sqrt(dim["length"] ** 2 + dim["width"] ** 2 + dim["thickness"] ** 2)


def case_columns(frame: pd.DataFrame) -> list:
    """The columns of a sample frame that are case columns (tmjax.cases)."""
    return [c for c in frame.columns if c in FIELD_BY_NAME]


def check_cases(s: Scenario, n: int = 256) -> None:
    """Validate the case columns of the first ``n`` samples of every stratum and of the
    extremes of every distribution (before anything is compiled), and that no release
    point lies inside a target."""
    from .targets import footprint_distance

    strata = s.strata()
    for _, st in strata.iterrows():
        frame = sample_stratum(s, st, 0, n)
        entry = s.inventory[int(st["entry"])]
        for edge in (0.0, 1.0 - 1e-12):  # every quantity at its low, then its high end
            extreme = sample_stratum_with(s, st, edge)
            frame = pd.concat([frame, extreme], ignore_index=True)
        where = (
            f"inventory zone {entry.zone!r} ({entry.missile}), "
            f"intensity class {int(st['intensity'])}"
        )
        try:
            normalise_cases(frame[case_columns(frame)])
            if entry.at_rest:  # a body lying on the ground, a field the restart is exact for
                from ..liftoff import check_cases as check_liftoff

                check_liftoff(frame[case_columns(frame)])
        except CaseError as exc:
            raise ScenarioError(f"{where}: {exc}") from None
        margin = frame["target_margin"].to_numpy() if "target_margin" in frame else 0.0
        inside = (
            footprint_distance(
                s.layout, frame[["site_x", "site_y"]].to_numpy(), frame["z0"].to_numpy()
            )
            <= margin
        )
        if inside.any():
            i = int(np.argmax(inside))
            within = (
                f"within the body's bounding radius {frame['target_margin'][i]:.4g} m of a "
                "target (montecarlo.contact = 'body_bound')"
                if s.contact == "body_bound"
                else "inside a target"
            )
            raise ScenarioError(
                f"{where}: release point ({frame['site_x'][i]:.4g}, {frame['site_y'][i]:.4g}, "
                f"{frame['z0'][i]:.4g}) m lies {within}; zones and release "
                "heights must keep objects outside the targets"
            )


def sample_stratum_with(s: Scenario, stratum: pd.Series, value: float) -> pd.DataFrame:
    """One sample with every uniform equal to ``value`` (the distributions' extremes)."""
    return sample_stratum(s, stratum, 0, 1, u=np.full((1, len(RANDOM_COLUMNS)), value))
