"""Ground effect: height-dependent aerodynamic coefficients near the ground (report Appendix C).

The report measured every shape at several heights above a ground plane (Section III-A-2,
L899: "so-called 'ground effect' results from the constraining effects of a solid boundary
on the flow. The effect decreases as distance from the solid boundary increases") and
printed the smoothed coefficients in Tables C-3 .. C-13 (cylinders), C-18 .. C-24 (plank)
and C-29 .. C-31 (car on the ground), but its program never used them (footnote to Section
III, L4557: "the capability of varying aerodynamic coefficients as a function of elevation
is not currently a part of the computer program"). This module adds that capability.

Model (docs/ground_effect.md). The loads of a body near the ground are the free-air loads
of :mod:`tmjax.aerodynamics` (unchanged) plus an *increment*

    Delta F = q A_ref w_h (Delta C_D X + s Delta C_S Y + Delta C_L Z)
    Delta M = q A_ref L_ref w_h (-s Delta C_roll X + Delta C_m Y - s Delta C_n Z)

written in the tunnel wind axes of Section III (L1002-L1006: forces positive downwind X,
to the right Y and up Z; moments positive left side up about X, nose up about Y, nose
right about Z), where

* Delta C_k(psi, phi, h) = C_k,ground(psi, h) - C_k,free(psi) is the change of a table
  from the free-air table of the same test configuration (a *series*:
  ``tmjax/data/ground_effect.toml``), so the free-air model the report reproduction uses is
  untouched and a missile whose free-air table is another configuration's (the rod's C-2,
  the car's Table 4-7) receives only the measured change;
* X = v_rel/|v_rel| (the air relative to the body, inertial), Z = the ground normal's part
  perpendicular to X (normalised), Y = Z x X; in the tunnel X and Y lie in the ground plane;
* psi = the angle between the body's long axis and the relative wind folded into
  [0, 90] deg (the tables' sweep angle); the mirror in the vertical plane of the wind is a
  symmetry of body + ground, F -> S F, M -> det(S) S M with S = diag(1, -1, 1), so the
  mirror-odd increments (C_S, C_roll, C_n) are multiplied by s = u_Y / sqrt(u_Y^2 + u_Z^2),
  u the upwind end of the axis: +1 for a level axis yawed to the right (+Y), -1 to the
  left (the tables), and between them continuously, 0 when the axis lies in the wind's
  vertical plane, where the configuration is its own mirror image and they must vanish
  (a sign +-1 there would make the loads jump as a pitched body crossed that plane);
* h = the height of the body over the series' length (diameter, plank width, car
  height): the tables' own definition, the clearance of the lowest point of a body
  parallel to the ground (sidecar key ``ground_height_definition``), generalised to a
  tilted body by ``height_rule`` (:data:`HEIGHT_RULES`; default ``strip``: each
  cross-section along the axis at its own clearance, averaged over the length);
* phi = 90 deg - the tunnel roll of the plank, the tunnel roll being the angle of the
  plank's width axis to the ground (0 = lying flat), as for the free-air plank blocks;
* w_h = 1 - (X . e_z)^2, the horizontal fraction of the relative wind squared: the tables
  are for a wind parallel to the ground, and w_h takes the increment smoothly to zero for a
  vertical relative wind, where the tunnel frame does not exist.

Height interpolation: linear in h between the measured heights of a series (the report
program's rule for its tables, IPA = IPP = 2); below the lowest measured height the
lowest table holds (no extrapolation toward contact); above the highest measured height
h_top the increment falls to zero at h_free = 2.98 (``free_air_height``: Section III-C,
L1079, "the h/d value at 2.98 may be considered as free of ground effects") along the
cubic smoothstep 1 - 3 s^2 + 2 s^3, s = (h - h_top)/(h_free - h_top). The smoothstep
joins free air with zero slope: a missile crosses h_free on nearly every descent, and
a coefficient that is continuous with continuous slope there adds no kink to the vector
field (the solver's and the sensitivities' error control see none); between the
measured heights the interpolation has the same kinks as the report's linear table
interpolation in angle. These nodes, the smoothstep's joins and the ground tables' attitude
nodes are declared to the solver as kink surfaces (:func:`ground_kink_distances`, part of
``SixDof.kinks`` with ground effect on; docs/ground_effect.md §4).
"""

from __future__ import annotations

import tomllib
from functools import cache
from importlib import resources
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .aero_tables import load_table, table_info
from .missiles import missile_entry
from .units import to_si

__all__ = [
    "GroundEffect",
    "GroundEffectError",
    "ground_model",
    "ground_series",
    "ground_loads",
    "ground_kink_distances",
    "clearance",
    "height_weight",
    "increment_coefficients",
    "strip_weights",
    "supports_ground_effect",
    "COEFFICIENTS",
    "GROUND_EFFECT_MODES",
    "HEIGHT_RULES",
]

#: Values of the case column ``ground_effect``.
GROUND_EFFECT_MODES = ("off", "on")
#: How the height of a body tilted to the ground enters the tables (docs/ground_effect.md
#: "h"): ``strip`` = the increment at the clearance of each cross-section along the long
#: axis, averaged over the length, with the moment of its distribution (default); ``mid``
#: = the clearance of the mid-length cross-section; ``lowest`` = the clearance of the
#: body's lowest point applied to the whole body (the rule of the first version). All
#: three are the tables' own definition for a body parallel to the ground.
HEIGHT_RULES = ("strip", "mid", "lowest")
#: Normalised height span below which the strip average is its two-term series.
_STRIP_SPAN_MIN = 1e-6
#: Order of the increment coefficients (tunnel wind axes of Section III).
COEFFICIENTS = ("CD", "CS", "CL", "Croll", "Cm", "Cn")
#: Coefficients that change sign under the mirror in the wind's vertical plane; they
#: vanish at psi = 0 and 90 deg for a body symmetric fore and aft (module docstring).
_MIRROR_ODD = ("CS", "Croll", "Cn")
_EPS = 1e-12


class GroundEffectError(ValueError):
    """Ground effect requested for a missile without ground-plane data (names the missile)."""


class GroundEffect(eqx.Module):
    """Ground-effect increments of one missile (immutable pytree of NumPy constants).

    Attributes
    ----------
    alpha_deg : (n,)  sweep angle psi grid [deg]
    phi_deg : (m,)  model roll of each block [deg] (one block for cylinders and the car)
    heights : (k,)  measured heights, increasing, in units of ``scale``
    increments : (m, k, n, 6)  Delta C (CD, CS, CL, Croll, Cm, Cn), tunnel wind axes,
        about the body reference point (the free-air tables' moment centre)
    free_air_height : float  h_free, where the increment reaches zero [scale units]
    scale : float  the length that normalises the height (d, plank width, car height) [m]
    half_extent : (3,)  half dimensions of the body along body x, y, z [m]
    shape : str (static)  "cylinder" (lowest point on the end rim) or "box" (a corner)
    tables : tuple (static)  the report tables used
    height_rule : str (static)  one of :data:`HEIGHT_RULES`
    """

    alpha_deg: np.ndarray
    phi_deg: np.ndarray
    heights: np.ndarray
    increments: np.ndarray
    free_air_height: float
    scale: float
    half_extent: np.ndarray
    shape: str = eqx.field(static=True)
    tables: tuple = eqx.field(static=True, default=())
    height_rule: str = eqx.field(static=True, default="strip")

    def __check_init__(self):
        if self.height_rule not in HEIGHT_RULES:
            raise GroundEffectError(
                f"height_rule: {self.height_rule!r}; valid: {', '.join(HEIGHT_RULES)}"
            )


# ---------------------------------------------------------------------------------------
# Series and their increments (construction, NumPy)
# ---------------------------------------------------------------------------------------


@cache
def _series_file() -> dict:
    path = Path(str(resources.files("tmjax") / "data" / "ground_effect.toml"))
    return tomllib.loads(path.read_text())


def ground_series() -> dict:
    """The ground-effect series of ``tmjax/data/ground_effect.toml`` (name -> entry)."""
    return dict(_series_file()["series"])


def default_height_rule() -> str:
    """``height_rule`` of ``tmjax/data/ground_effect.toml`` (one of :data:`HEIGHT_RULES`)."""
    return str(_series_file().get("height_rule", "strip"))


def free_air_height() -> float:
    """h_free of ``tmjax/data/ground_effect.toml`` (Section III-C, L1079) [series units]."""
    return float(_series_file()["free_air_height"])


def _tunnel_columns(table, alpha) -> np.ndarray:
    """(n, 6) tunnel-axis coefficients of a one-block table on the angle grid ``alpha``
    (linear interpolation; a coefficient the table does not print is zero)."""
    grid = np.asarray(table.alpha_deg)
    out = []
    for name in COEFFICIENTS:
        col = np.asarray(table.column_or_zero(name))[0]
        out.append(np.interp(alpha, grid, col))
    return np.stack(out, -1)


def _table_height(table_id: str) -> float:
    meta = table_info(table_id).metadata
    if "ground_height" not in meta:
        raise GroundEffectError(f"table {table_id}: no ground_height in its sidecar")
    return float(meta["ground_height"])


def _corner_to_centre(coef: np.ndarray, alpha, *, x_lever: float, z_lever: float) -> np.ndarray:
    """Move the moment centre of car coefficients from the lower front corner to the centroid.

    Table C-1 / Section III-C (L1034): the car tables' moments are about "the corner formed
    by the nose and bottom of the body in the vertical plane of symmetry"; the free-air car
    model's moments are about the centroid of volume (Table 4-7). Rigid-body transfer
    M_O = M_corner + (r_corner - r_O) x F in the tunnel frame of the canonical attitude
    (nose into the wind, yawed right by psi, upright): r_corner - r_O = x_lever b1 + z_lever
    b3 (units of L), b1 = (-cos psi, sin psi, 0), b3 = (0, 0, 1).
    """
    a = np.deg2rad(alpha)
    b1 = np.stack([-np.cos(a), np.sin(a), np.zeros_like(a)], -1)
    r = x_lever * b1 + z_lever * np.array([0.0, 0.0, 1.0])
    force = coef[:, 0:3]  # (CD, CS, CL) along (X, Y, Z)
    moment = np.stack([-coef[:, 3], coef[:, 4], -coef[:, 5]], -1)  # vector in (X, Y, Z)
    moment = moment + np.cross(r, force)
    out = coef.copy()
    out[:, 3], out[:, 4], out[:, 5] = -moment[:, 0], moment[:, 1], -moment[:, 2]
    return out


def _series_increments(name: str, alpha, *, car_levers=None) -> tuple[np.ndarray, np.ndarray, list]:
    """Measured heights (k,), increments (k, n, 6) on grid ``alpha`` and tables of one series.

    C-7 (truncated at 45 deg) contributes only the angles it prints; the others are filled
    by the height interpolation without it (:func:`_fill_missing_rows`).
    """
    entry = ground_series()[name]
    ref = _tunnel_columns(load_table(entry["free_air"]), alpha)
    rows = []
    for tid in entry["tables"]:
        table = load_table(tid)
        coef = _tunnel_columns(table, alpha)
        printed = alpha <= float(np.max(table.alpha_deg)) + 1e-9
        delta = coef - ref
        if car_levers is not None:
            delta = _corner_to_centre(coef, alpha, **car_levers) - _corner_to_centre(
                ref, alpha, **car_levers
            )
        rows.append((_table_height(tid), delta, printed))
    rows.sort(key=lambda r: r[0])
    heights = np.array([r[0] for r in rows])
    deltas = np.stack([r[1] for r in rows])
    printed = np.stack([r[2] for r in rows])
    deltas = _fill_missing_rows(heights, deltas, printed)
    return heights, deltas, [entry["free_air"], *entry["tables"]]


def _fill_missing_rows(heights, deltas, printed):
    """Angles a table does not print take the height interpolation of the other heights
    (with zero at h_free): for C-7 (h/d 1.6, 0..45 deg) the angles above 45 deg."""
    out = deltas.copy()
    for j in range(len(heights)):
        for i in np.nonzero(~printed[j])[0]:
            others = [k for k in range(len(heights)) if k != j and printed[k, i]]
            values = np.stack([deltas[k, i] for k in others])
            out[j, i] = _height_profile(heights[j], np.array([heights[k] for k in others]), values)
    return out


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return 1.0 - s * s * (3.0 - 2.0 * s)


def _height_profile(h, heights, values):
    """NumPy twin of :func:`height_weight` applied to node values (k, ...) at one height."""
    h_free = free_air_height()
    if h >= heights[-1]:
        return values[-1] * _smoothstep((h - heights[-1]) / (h_free - heights[-1]))
    if h <= heights[0]:
        return values[0]
    j = int(np.searchsorted(heights, h)) - 1
    t = (h - heights[j]) / (heights[j + 1] - heights[j])
    return (1.0 - t) * values[j] + t * values[j + 1]


def _resample(heights_to, heights, values):
    return np.stack([_height_profile(h, heights, values) for h in heights_to])


def _merge(parts):
    """Put several (heights, increments) on the union of their heights (each part keeps its
    own interpolation and smoothstep at the nodes it does not have)."""
    grid = np.unique(np.concatenate([p[0] for p in parts]))
    return grid, [_resample(grid, h, v) for h, v in parts]


def _force_mirror_zeros(deltas, alpha):
    """Mirror-odd increments (CS, Croll, Cn) set to zero at psi = 0 and 90 deg, where the
    fold of the attitude changes the sign s (module docstring): the loads stay continuous.
    The cylinder and flat/edge plank tables are zero there already (validated); the car's
    moments (corner data moved to the centroid) and the roll-30 plank are not exactly."""
    out = deltas.copy()
    edge = np.isclose(alpha, 0.0) | np.isclose(alpha, 90.0)
    for name in _MIRROR_ODD:
        out[..., edge, COEFFICIENTS.index(name)] = 0.0
    return out


def _cylinder_series(entry: dict, regime: str) -> str:
    """The series of a cylinder: its Reynolds regime and the nearest tested L/d."""
    dims = {k: to_si(entry[k], "length", field=f"missiles.{k}") for k in ("length", "diameter")}
    ratio = dims["length"] / dims["diameter"]
    candidates = [
        (abs(np.log(ratio / float(s["length_to_diameter"]))), n)
        for n, s in ground_series().items()
        if s["body"] == "cylinder" and s["regime"] == regime
    ]
    if not candidates:
        raise GroundEffectError(
            f"ground_effect: no ground-plane cylinder tables in regime {regime!r}"
        )
    return min(candidates)[1]


def supports_ground_effect(key: str) -> bool:
    """Whether missile ``key`` has ground-plane data (report cylinders, plank, car)."""
    try:
        _check_supported(key)
    except GroundEffectError:
        return False
    return True


def _check_supported(key: str) -> dict:
    entry = missile_entry(key)
    shape = entry["shape"]
    report_cylinder = {"C-10", "C-2"}
    if shape == "cylinder" and set(entry.get("aero", {}).values()) <= report_cylinder:
        return entry
    if shape == "plank" and key == "plank":
        return entry
    if shape == "car" and all(
        ("table" in b and str(b["table"]) in ("4-7", "C-28")) for b in entry["aero_blocks"]
    ):
        return entry
    raise GroundEffectError(
        f"ground_effect: missile {key!r} (shape {shape!r}) has no ground-plane tables; the "
        "report measured the L/d 14.1 and 36 cylinders (tables C-10/C-2 bodies), the 1:3:36 "
        "plank and the car (docs/ground_effect.md); use ground_effect = 'off'"
    )


def ground_model(
    key: str, regime: str | None = None, height_rule: str | None = None
) -> GroundEffect:
    """The :class:`GroundEffect` of missile ``key`` (Reynolds ``regime`` for cylinders).

    ``height_rule``: one of :data:`HEIGHT_RULES`; ``None`` = the data file's default
    (``strip``).
    """
    rule = default_height_rule() if height_rule is None else str(height_rule)
    if rule not in HEIGHT_RULES:
        raise GroundEffectError(f"height_rule: {rule!r}; valid: {', '.join(HEIGHT_RULES)}")
    return _ground_model(key, regime, rule)


@cache
def _ground_model(key: str, regime: str | None, height_rule: str) -> GroundEffect:
    entry = _check_supported(key)
    shape = entry["shape"]
    dims = {
        k: to_si(entry[k], "length", field=f"missiles.{k}")
        for k in ("length", "diameter", "width", "thickness")
        if k in entry
    }
    h_free = free_air_height()
    if shape == "cylinder":
        regime = regime or entry["default_regime"]
        name = _cylinder_series(entry, regime)
        alpha = np.asarray(load_table(entry["aero"][regime]).alpha_deg)
        h, d, tables = _series_increments(name, alpha)
        lift_from = ground_series()[name].get("lift_from")
        if lift_from:  # the series prints no C_L: tunnel C_L increments of another series
            hl, dl, tl = _series_increments(lift_from, alpha)
            only_lift = np.zeros_like(dl)
            only_lift[..., COEFFICIENTS.index("CL")] = dl[..., COEFFICIENTS.index("CL")]
            d[..., COEFFICIENTS.index("CL")] = 0.0
            grid, (d, dl) = _merge([(h, d), (hl, only_lift)])
            h, d, tables = grid, d + dl, tables + tl
        blocks, phis = [d], [0.0]
        scale = dims["diameter"]
        half = np.array([dims["length"], dims["diameter"], dims["diameter"]]) / 2.0
        body_shape = "cylinder"
    elif shape == "plank":
        alpha = np.asarray(load_table("C-14").alpha_deg)
        parts, phis, tables = [], [], []
        for sname, s in ground_series().items():
            if s["body"] != "plank":
                continue
            h, d, t = _series_increments(sname, alpha)
            parts.append((h, d))
            phis.append(90.0 - float(s["tunnel_roll_deg"]))
            tables += t
        grid, blocks = _merge(parts)
        order = np.argsort(phis)
        phis = [phis[i] for i in order]
        blocks = [blocks[i] for i in order]
        # tunnel roll 60 (model phi 30, C-16 missing in free air and never measured near the
        # ground): the mean of the roll-30 and roll-90 increments, as the free-air C-16 block
        i0, i60 = phis.index(0.0), phis.index(60.0)
        blocks.insert(i0 + 1, 0.5 * (blocks[i0] + blocks[i60]))
        phis.insert(i0 + 1, 30.0)
        h = grid
        scale = dims["width"]
        half = np.array([dims["length"], dims["width"], dims["thickness"]]) / 2.0
        body_shape = "box"
    else:  # car
        alpha = np.asarray(load_table("C-28").alpha_deg)
        levers = {"x_lever": 0.5, "z_lever": -0.5 * dims["thickness"] / dims["length"]}
        h, d, tables = _series_increments("car", alpha, car_levers=levers)
        blocks, phis = [d], [0.0]
        scale = dims["thickness"]
        half = np.array([dims["length"], dims["width"], dims["thickness"]]) / 2.0
        body_shape = "box"
    increments = _force_mirror_zeros(np.stack(blocks), alpha)
    if h[-1] >= h_free:
        raise GroundEffectError(
            f"ground_effect: measured height {h[-1]} >= free_air_height {h_free}"
        )
    return GroundEffect(
        alpha_deg=_frozen(alpha),
        phi_deg=_frozen(phis),
        heights=_frozen(h),
        increments=_frozen(increments),
        free_air_height=float(h_free),
        scale=float(scale),
        half_extent=_frozen(half),
        shape=body_shape,
        tables=tuple(dict.fromkeys(tables)),
        height_rule=height_rule,
    )


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


# ---------------------------------------------------------------------------------------
# Evaluation (JAX, one item; vmapped by the engine)
# ---------------------------------------------------------------------------------------


def clearance(ge: GroundEffect, position_O, T):
    """Height of the body's lowest point above the ground z = 0 [m].

    Box (plank, car): the lowest corner, z_O - sum_i |T_3i| e_i with e the half extents
    along the body axes. Cylinder: the lowest point of an end rim, z_O - (L/2)|T_31| -
    (d/2) sqrt(1 - T_31^2) (T_31 = z-component of the axis). These are the tables' height
    definitions (sidecar ``ground_height_definition``) for a body parallel to the ground.
    """
    tz = T[2]  # z-components of the body axes
    if ge.shape == "cylinder":
        axial = jnp.abs(tz[0])
        radial = jnp.sqrt(jnp.maximum(1.0 - tz[0] ** 2, 0.0) + 1e-300)
        return position_O[2] - ge.half_extent[0] * axial - ge.half_extent[1] * radial
    return position_O[2] - jnp.sum(jnp.abs(tz) * ge.half_extent)


def section_clearance(ge: GroundEffect, position_O, T):
    """Clearance of the mid-length cross-section's lowest point and its change along the body.

    Returns (h_mid, span) [m]: the cross-section at axial station xi (body x, -L/2..L/2)
    has its lowest point at h_mid + span xi / L, with span = L T_31 (the long axis' climb
    over the length). Cylinder: h_mid = z_O - (d/2) sqrt(1 - T_31^2) (a circle of diameter
    d perpendicular to the axis); box: h_mid = z_O - |T_32| e_y - |T_33| e_z. The lower
    end's section, h_mid - |span|/2, is the body's lowest point (:func:`clearance`).
    """
    tz = T[2]
    if ge.shape == "cylinder":
        radial = jnp.sqrt(jnp.maximum(1.0 - tz[0] ** 2, 0.0) + 1e-300)
        h_mid = position_O[2] - ge.half_extent[1] * radial
    else:
        h_mid = position_O[2] - jnp.sum(jnp.abs(tz[1:]) * ge.half_extent[1:])
    return h_mid, 2.0 * ge.half_extent[0] * tz[0]


#: Gauss-Legendre 3-point nodes and weights on [-1, 1] (exact to degree 5).
_GAUSS_X = np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
_GAUSS_W = np.array([5.0, 8.0, 5.0]) / 9.0


def strip_weights(ge: GroundEffect, h_mid, span):
    """Height weights averaged along the length of a tilted body: (mean (k,), moment (k,)).

    The cross-section at xi/L = t in [-1/2, 1/2] is at normalised height h(t) = h_mid + span t.
    ``mean`` = integral over t of :func:`height_weight` (the increment of the whole body is
    the mean of its cross-sections'), ``moment`` = integral of t times it (the first
    moment of that distribution along the axis, whose force moment about the mid-length
    is L b1 x (moment-weighted force)). Exact: the weights are polynomials of degree <= 3
    in h between the measured heights and h_free (linear hats, smoothstep, constants), and
    the integral is taken piecewise between those break points with 3-point Gauss-Legendre
    (exact to degree 5; the first moment is of degree 4). For |span| below 1e-6 the
    two-term series (mean = w(h_mid), moment = span w'(h_mid)/12) is used instead of the
    0/0 quotient (its error, O(span^2 w''), is below 1e-12).
    """
    width = jnp.abs(span)
    wide = width > _STRIP_SPAN_MIN
    safe = jnp.where(wide, width, 1.0)
    lo, hi = h_mid - 0.5 * safe, h_mid + 0.5 * safe
    breaks = jnp.concatenate([ge.heights, jnp.array([ge.free_air_height])])
    edges = jnp.concatenate([lo[None], jnp.clip(breaks, lo, hi), hi[None]])
    a, b = edges[:-1], edges[1:]  # (k + 2,) segments, lengths >= 0, summing to ``safe``
    u = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * _GAUSS_X[None, :]  # (k + 2, 3)
    gw = 0.5 * (b - a)[:, None] * _GAUSS_W[None, :]
    w = jax.vmap(jax.vmap(lambda x: height_weight(ge, x)))(u)  # (k + 2, 3, k)
    t = (u - h_mid) / safe  # t in [-1/2, 1/2] along |span|; sign of span below
    mean_wide = jnp.einsum("ij,ijk->k", gw, w) / safe
    moment_wide = jnp.sign(span) * jnp.einsum("ij,ijk->k", gw * t, w) / safe
    w_mid, dw_mid = jax.jvp(lambda x: height_weight(ge, x), (h_mid,), (jnp.ones_like(h_mid),))
    mean = jnp.where(wide, mean_wide, w_mid)
    moment = jnp.where(wide, moment_wide, span * dw_mid / 12.0)
    return mean, moment


def height_weight(ge: GroundEffect, h):
    """Weights (k,) of the measured heights at normalised height ``h`` (sum <= 1).

    Linear between measured heights; the lowest height's table below it; above the
    highest h_top its weight is the smoothstep 1 - 3 s^2 + 2 s^3, s = (h - h_top)/(h_free
    - h_top) clipped to [0, 1] (module docstring).
    """
    nodes = ge.heights
    k = nodes.shape[0]
    top = nodes[-1]
    s = jnp.clip((h - top) / (ge.free_air_height - top), 0.0, 1.0)
    fade = 1.0 - s * s * (3.0 - 2.0 * s)
    if k == 1:
        return jnp.reshape(fade, (1,))
    hc = jnp.clip(h, nodes[0], top)
    eye = jnp.eye(k)
    inner = jax.vmap(lambda row: jnp.interp(hc, nodes, row))(eye)  # hat functions
    return jnp.where(h >= top, eye[-1] * fade, inner)


def increment_coefficients(ge: GroundEffect, psi_deg, phi_deg, h, *, weights=None):
    """Delta C (CD, CS, CL, Croll, Cm, Cn) at sweep angle psi, model roll phi [deg] and
    normalised height h, canonical attitude (nose into the wind, yawed right).

    ``weights``: height weights (k,) to use instead of :func:`height_weight` at ``h``
    (the strip average of :func:`strip_weights`).
    """
    w = height_weight(ge, h) if weights is None else weights  # (k,)
    per_height = jnp.tensordot(w, ge.increments, axes=([0], [1]))  # (m, n, 6)
    per_block = jax.vmap(
        lambda blk: jax.vmap(lambda col: jnp.interp(psi_deg, ge.alpha_deg, col))(blk.T)
    )(per_height)  # (m, 6)
    if ge.phi_deg.shape[0] == 1:
        return per_block[0]
    return jax.vmap(lambda col: jnp.interp(phi_deg, ge.phi_deg, col))(per_block.T)


def ground_kink_distances(ge: GroundEffect, T, position_O, v_rel_inertial, *, declared_alpha=None):
    """Signed distances to where the increment of :func:`ground_loads` has a kink.

    The ground model is continuous, but linear interpolation puts slope jumps at its nodes
    (docs/ground_effect.md §4, "Kinks of the ground model"). Returned, in this order:

    * **heights** (normalised by ``scale``): the height the rule reads minus each break
      b_j = (measured heights of the series, Tables C-4 .. C-13, C-18 .. C-24, C-29;
      then h_free, the smoothstep's end, Section III-C L1079). ``lowest``: the body's
      lowest point (:func:`clearance`); ``mid``: the mid-length cross-section; ``strip``:
      both ends of the strip, h_mid -+ |span|/2, where the integrand's nodes enter and
      leave the body (the strip average's slope is continuous for a tilted body, its
      curvature jumps there; for a level body both ends are the one height and the kink
      is that of the tables). These distances are large far from the ground and cross
      nothing there.
    * **attitude** nodes of the ground tables not already declared by the free-air model
      (:func:`tmjax.aerodynamics.kink_distances`): psi minus the angle nodes that are not
      in ``declared_alpha`` (the free-air model's angle grid; none for the report's
      missiles, whose ground series were put on the free-air grid), phi minus the interior
      roll blocks (plank: 30, 60 deg), and the folds of the attitude and the clearance:
      T_32 (the width axis level: the fold of phi = 90 - asin|T_32| and of the box's
      lowest corner), T_33 (box), T_31 (``lowest`` rule: which end is the lowest point).
      Each is **gated** by the height, g = max(a, h_low - h_free) with h_low the lowest
      point's normalised clearance: above h_free, where the increment is zero, g > 0 and
      crosses nothing (no step is cut for a kink that is not there); below, g = a. The
      gate is continuous; its only other zero is h_low = h_free, itself a declared break.

    Parameters
    ----------
    ge : GroundEffect;  T : (3, 3) body-to-inertial rotation (eq. II-13)
    position_O : (3,) inertial position of the reference point [m]
    v_rel_inertial : (3,) air velocity relative to the reference point, inertial [m/s]
    declared_alpha : angle nodes [deg] already declared as kinks (``None``: none)
    """
    breaks = jnp.concatenate([jnp.asarray(ge.heights), jnp.array([ge.free_air_height])])
    low = clearance(ge, position_O, T) / ge.scale
    h_mid, span = section_clearance(ge, position_O, T)
    h_mid, span = h_mid / ge.scale, span / ge.scale
    if ge.height_rule == "lowest":
        levels = [low]
    elif ge.height_rule == "mid":
        levels = [h_mid]
    else:
        half = 0.5 * jnp.abs(span)
        levels = [h_mid - half, h_mid + half]
    parts = [level - breaks for level in levels]
    tz = T[2]
    attitude = []
    nodes = ge.alpha_deg[1:-1]
    if _concrete(nodes) and declared_alpha is not None and _concrete(declared_alpha):
        nodes = np.setdiff1d(np.asarray(nodes), np.asarray(declared_alpha))
    # (traced grids, e.g. a model passed through eqx.filter_jit: all nodes; a node declared
    # twice changes no step, the controller takes the nearest crossing)
    if nodes.shape[0]:
        X, _ = _unit(v_rel_inertial)
        c = jnp.dot(T[:, 0], X)
        psi = jnp.rad2deg(jnp.arctan2(jnp.sqrt(jnp.maximum(1.0 - c * c, 0.0) + 1e-300), jnp.abs(c)))
        attitude.append(psi - nodes)
    if ge.phi_deg.shape[0] > 2:
        roll_t = jnp.rad2deg(jnp.arcsin(jnp.clip(jnp.abs(tz[1]), 0.0, 1.0)))
        attitude.append((90.0 - roll_t) - ge.phi_deg[1:-1])
    folds = []
    if ge.shape == "box":  # the plank's roll fold and the lowest corner's switches
        folds += [tz[1], tz[2]]
    if ge.height_rule == "lowest":
        folds.append(tz[0])
    if folds:
        attitude.append(jnp.stack(folds))
    if attitude:
        outside = low - ge.free_air_height
        parts.append(jnp.maximum(jnp.concatenate(attitude), outside))
    return jnp.concatenate(parts)


def _concrete(a) -> bool:
    """Whether ``a`` is a concrete array (not a tracer)."""
    return not isinstance(a, jax.core.Tracer)


def _unit(v):
    sq = jnp.sum(v * v)
    ok = sq > _EPS**2
    n = jnp.sqrt(jnp.where(ok, sq, 1.0))
    return jnp.where(ok, v / n, 0.0 * v), jnp.where(ok, n, 0.0)


class GroundLoads(eqx.Module):
    """Ground-effect increment at one instant: force [N] and moment [N m] in body axes
    (about the reference point), the normalised height h and the coefficients Delta C."""

    force: jnp.ndarray
    moment: jnp.ndarray
    height: jnp.ndarray
    coefficients: jnp.ndarray


def ground_loads(
    ge: GroundEffect, T, position_O, v_rel_inertial, *, density, area, length
) -> GroundLoads:
    """The ground-effect increment of the loads (module docstring; Appendix C ground tables).

    Parameters
    ----------
    ge : GroundEffect
    T : (3, 3) body-to-inertial rotation (eq. II-13)
    position_O : (3,) inertial position of the body reference point [m]
    v_rel_inertial : (3,) air velocity relative to the reference point, inertial [m/s]
    density [kg/m^3]; area A_ref [m^2]; length L_ref [m]
    """
    X, speed = _unit(v_rel_inertial)
    ez = jnp.array([0.0, 0.0, 1.0])
    horizontal = 1.0 - X[2] ** 2  # w_h
    Z, _ = _unit(ez - X[2] * X)
    Y = jnp.cross(Z, X)
    b1, b2 = T[:, 0], T[:, 1]
    c = jnp.dot(b1, X)
    sin_psi = jnp.sqrt(jnp.maximum(1.0 - c * c, 0.0) + 1e-300)
    psi = jnp.rad2deg(jnp.arctan2(sin_psi, jnp.abs(c)))
    upwind = jnp.where(c > 0.0, -1.0, 1.0) * b1  # the end of the axis that faces the wind
    # mirror factor of the odd increments: the horizontal share of the upwind end's
    # cross-flow direction, +1 yawed right, -1 left, 0 in the wind's vertical plane
    up_y, up_z = jnp.dot(upwind, Y), jnp.dot(upwind, Z)
    s = up_y / jnp.sqrt(up_y * up_y + up_z * up_z + _EPS**2)
    roll_t = jnp.rad2deg(jnp.arcsin(jnp.clip(jnp.abs(b2[2]), 0.0, 1.0)))  # width axis to ground
    phi = 90.0 - roll_t
    h = jnp.maximum(clearance(ge, position_O, T), 0.0) / ge.scale
    q = 0.5 * density * speed**2 * horizontal
    if ge.height_rule == "lowest":
        cd, cs, cl, croll, cm, cn = increment_coefficients(ge, psi, phi, h)
        couple = jnp.zeros(3)
    else:
        h_mid, span = section_clearance(ge, position_O, T)
        h_mid, span = h_mid / ge.scale, span / ge.scale
        if ge.height_rule == "mid":
            cd, cs, cl, croll, cm, cn = increment_coefficients(ge, psi, phi, h_mid)
            couple = jnp.zeros(3)
        else:  # strip: mean over the cross-sections, and the moment of their forces
            mean, first = strip_weights(ge, h_mid, span)
            cd, cs, cl, croll, cm, cn = increment_coefficients(ge, psi, phi, h, weights=mean)
            d1, s1, l1 = increment_coefficients(ge, psi, phi, h, weights=first)[:3]
            lever = 2.0 * ge.half_extent[0]  # the body's length along b1
            couple = q * area * lever * jnp.cross(b1, d1 * X + s * s1 * Y + l1 * Z)
    force = q * area * (cd * X + s * cs * Y + cl * Z)
    moment = q * area * length * (-s * croll * X + cm * Y - s * cn * Z) + couple
    return GroundLoads(
        force=T.T @ force,
        moment=T.T @ moment,
        height=h,
        coefficients=jnp.stack([cd, cs, cl, croll, cm, cn]),
    )
