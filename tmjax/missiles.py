"""The missile catalogue (``tmjax/data/missiles.toml``) and the bodies built from it.

A :class:`Body` is everything the equations of motion need about one missile in one
case: mass properties (possibly with a CG offset), reference area and length, and the
aerodynamic model. Geometry and tables come from the catalogue (static); the mass and the
CG offset are case fields and may be traced (so ``jax.grad`` with respect to them works).

CG offset (report Section IV-A-2, line 1244: "produced by a point mass located at one end
... added to the total weight"; docs/model.md §cg-offset). For an offset c (fraction of the
length, + toward the nose) tmjax adds a point mass at x = sign(c) L/2:

* ``"added-mass"`` (default, the literal reading): m_p = 2|c| m/(1 - 2|c|), total m + m_p;
* ``"fixed-total"``: m_p = 2|c| m, the rest of the body scaled to m - m_p, total m.
"""

from __future__ import annotations

import tomllib
from functools import cache, lru_cache
from importlib import resources
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .aero_tables import load_table, table_info
from .aerodynamics import CylinderAero, OctantAero, cylinder_from_table, octant_from_tables
from .rigid_body import MassProperties, Part, build_mass_properties
from .units import FOOT, LBM_FT2, POUND_MASS, to_si

__all__ = ["Body", "catalogue", "missile_entry", "make_body", "aero_model", "CG_CONSTRUCTIONS"]

CG_CONSTRUCTIONS = ("added-mass", "fixed-total")


@lru_cache(maxsize=1)
def catalogue() -> dict:
    """The parsed missile catalogue, keyed by missile name."""
    path = Path(str(resources.files("tmjax") / "data" / "missiles.toml"))
    return tomllib.loads(path.read_text())


def missile_entry(key: str) -> dict:
    """Catalogue entry of missile ``key``; unknown keys list the valid ones."""
    cat = catalogue()
    if key not in cat:
        raise ValueError(f"missile: unknown missile {key!r}; valid: {sorted(cat)}")
    return cat[key]


class Body(eqx.Module):
    """One missile as the dynamics see it (a pytree; array fields may be batched/traced).

    Attributes
    ----------
    mass_properties : MassProperties  mass [kg], CG from the body origin [m], inertia [kg m^2]
    area : float  reference area A_ref [m^2]
    length : float  reference length L_ref (longest dimension) [m]
    aero : CylinderAero | OctantAero  static coefficient model
    """

    mass_properties: MassProperties
    area: float
    length: float
    aero: CylinderAero | OctantAero


def _dimensions(entry: dict) -> dict:
    out = {}
    for k in ("length", "diameter", "inner_diameter", "width", "thickness"):
        if k in entry:
            out[k] = to_si(entry[k], "length", field=f"missiles.{k}")
    return out


def _reference_area(entry: dict, dims: dict) -> float:
    spec = entry["reference_area"]
    if spec == "L*d":
        return dims["length"] * dims["diameter"]
    if spec == "L*w":
        return dims["length"] * dims["width"]
    return to_si(spec, "area", field="missiles.reference_area")


def _tunnel_to_model(table, out_of_plane: bool = False) -> dict:
    """Model-axis coefficients of a yaw-sweep table (docs/model.md §tunnel-to-model).

    In-plane: model C_D = C_D; model C_L (along u_w3) = tunnel C_S; model C_m (about u_w2)
    = tunnel C_n. Out-of-plane (only with ``out_of_plane``): model side force C_S (along
    u_w2) = -tunnel C_L; model C_n = -tunnel C_m; model C_roll = tunnel C_roll.

    The report's program does not use the out-of-plane coefficients of yaw-sweep data:
    "the lift coefficient in the yaw sweep data is not used in the computer program due to
    the symmetry requirements enforced by mapping aerodynamic data from one octant of the
    unit sphere onto the whole sphere. The neglected lift force is perpendicular to the
    plane formed by the wind vector and the car longitudinal axis" (Section IV, line 1462).
    tmjax follows it by default (catalogue key ``out_of_plane``). Measured on Table 4-6
    (plank runs 1-12): in-plane only, 9 of 12 max speeds within 10 %; with the
    out-of-plane terms (tunnel roll positive left side up) 6 of 12; with their signs
    reversed 6 of 12 (docs/model.md §out-of-plane).
    Coefficients the table does not print are zero by symmetry.
    """
    col = lambda n: np.asarray(table.column_or_zero(n))[0]  # noqa: E731
    zero = np.zeros_like(col("CD"))
    return {
        "CD": col("CD"),
        "CL": col("CS"),
        "Cm": col("Cn"),
        "CS": -col("CL") if out_of_plane else zero,
        "Cn": -col("Cm") if out_of_plane else zero,
        "Croll": col("Croll") if out_of_plane else zero,
    }


def _model_axes(table, phi) -> dict:
    """Coefficients of a table already in model axes (Table 4-7), roll block ``phi``."""
    ib = int(np.nonzero(np.asarray(table.phi_deg) == phi)[0][0])
    return {n: np.asarray(table.column_or_zero(n))[ib] for n in ("CD", "CS", "CL", "Croll", "Cm", "Cn")}


def _corner_to_centroid(table, transform: dict) -> dict:
    """Map a car yaw-sweep table (moments about the lower front corner) to Table 4-7's form.

    Table 4-7 is reproduced from C-25/C-26 to <= 5e-4 by C_m = C_n + l C_N + b C_A with
    C_N = C_D sin(a) + C_S cos(a), C_A = C_D cos(a) - C_S sin(a), l = 0.5 (mid-length) and
    an empirical b (docs/model.md §table-4-7; data/aero/T4-7.toml), model C_L = tunnel C_S,
    and the 0/90 deg rows of C_L and C_m forced to zero. The report applied the same kind of
    transform to the full-scale C-28 data for its CAR* runs but did not print the result;
    ``transform`` gives l and b (catalogue data).
    """
    alpha = np.asarray(table.alpha_deg)
    a = np.deg2rad(alpha)
    cd = np.asarray(table.column("CD"))[0]
    cs = np.asarray(table.column("CS"))[0]
    cn = np.asarray(table.column("Cn"))[0]
    normal = cd * np.sin(a) + cs * np.cos(a)
    axial = cd * np.cos(a) - cs * np.sin(a)
    cm = cn + float(transform["lever"]) * normal + float(transform["axial_offset"]) * axial
    edge = (alpha == 0.0) | (alpha == 90.0)
    return {"CD": cd, "CL": np.where(edge, 0.0, cs), "Cm": np.where(edge, 0.0, cm)}


@cache
def aero_model(key: str, regime: str | None = None):
    """The aerodynamic model of missile ``key`` in Reynolds ``regime`` (cylinders)."""
    entry = missile_entry(key)
    if entry["shape"] == "cylinder":
        regime = regime or entry["default_regime"]
        tables = entry["aero"]
        if regime not in tables:
            raise ValueError(
                f"regime: {regime!r} not available for {key}; valid: {sorted(tables)}"
            )
        return cylinder_from_table(load_table(tables[regime]))
    dims = _dimensions(entry)
    out_of_plane = bool(entry.get("out_of_plane", False))
    blocks, used = [], []
    for blk in entry["aero_blocks"]:
        if "interpolate" in blk:
            t1, t2 = (load_table(t) for t in blk["interpolate"])
            w = float(blk["weight_first"])
            c1, c2 = _tunnel_to_model(t1, out_of_plane), _tunnel_to_model(t2, out_of_plane)
            cols = {n: w * c1[n] + (1.0 - w) * c2[n] for n in c1}
            alpha = np.asarray(t1.alpha_deg)
            used.extend(blk["interpolate"])
        elif "transform" in blk:
            table = load_table(blk["table"])
            alpha = np.asarray(table.alpha_deg)
            cols = _corner_to_centroid(table, blk["transform"])
            used.append(blk["table"])
        else:
            table = load_table(blk["table"])
            alpha = np.asarray(table.alpha_deg)
            if table_info(blk["table"]).metadata.get("coefficient_axes", "").startswith("model"):
                cols = _model_axes(table, float(blk["phi"]))
            else:
                cols = _tunnel_to_model(table, out_of_plane)
            used.append(blk["table"])
        blocks.append((float(blk["phi"]), alpha, cols))
    return octant_from_tables(
        blocks,
        thickness_over_width=dims["thickness"] / dims["width"],
        tables=tuple(dict.fromkeys(used)),
    )


def _base_parts(entry: dict, mass) -> list[Part]:
    """Parts of the body without CG offset, scaled to total ``mass`` [kg] (traceable).

    The report's program computes cylinder inertia from the dimensions (RDINRT) without
    printing the formula: tmjax uses a uniform tube (pipes, schedule-40 walls) or a solid
    bar (pole, rod), I_xx = m (r_o^2 + r_i^2)/2, I_yy = I_zz = m [3 (r_o^2 + r_i^2) + L^2]/12;
    the plank is a uniform box; the car is its Table 4-8 parts with their CGs from the
    centroid of volume (eq. II-11; docs/model.md §mass-properties).
    """
    dims = _dimensions(entry)
    shape = entry["shape"]
    if shape == "cylinder":
        ro2 = (0.5 * dims["diameter"]) ** 2
        ri2 = (0.5 * dims.get("inner_diameter", 0.0)) ** 2
        axial = 0.5 * (ro2 + ri2)
        transverse = (3.0 * (ro2 + ri2) + dims["length"] ** 2) / 12.0
        inertia = mass * jnp.diag(jnp.array([axial, transverse, transverse]))
        return [Part(mass=mass, cg=jnp.zeros(3), inertia=inertia)]
    if shape == "plank":
        L, w, t = dims["length"], dims["width"], dims["thickness"]
        k = jnp.array([w**2 + t**2, L**2 + t**2, L**2 + w**2]) / 12.0
        return [Part(mass=mass, cg=jnp.zeros(3), inertia=mass * jnp.diag(k))]
    if shape == "car":
        nominal = sum(p["weight"] for p in entry["parts"]) * POUND_MASS
        scale = mass / nominal
        return [
            Part(
                mass=scale * p["weight"] * POUND_MASS,
                cg=jnp.asarray(p["cg"]) * FOOT,
                inertia=scale * jnp.diag(jnp.asarray(p["inertia"]) * LBM_FT2),
            )
            for p in entry["parts"]
        ]
    raise ValueError(f"missile shape {shape!r} not supported")


def nominal_mass(key: str) -> float:
    """Catalogue mass of missile ``key`` [kg] (the car: the sum of its Table 4-8 parts)."""
    entry = missile_entry(key)
    if entry["shape"] == "car":
        return sum(p["weight"] for p in entry["parts"]) * POUND_MASS
    return to_si(entry["weight"], "mass", field=f"missiles.{key}.weight")


def make_body(
    key: str,
    *,
    mass=None,
    cg_offset=0.0,
    regime: str | None = None,
    cg_construction: str = "added-mass",
) -> Body:
    """Build the :class:`Body` of catalogue missile ``key`` (mass and cg_offset traceable).

    Parameters
    ----------
    mass : float, optional  mass of the body before any CG-offset point mass [kg];
        default the catalogue weight.
    cg_offset : float  CG offset as a fraction of the length, + toward the nose [-]
    regime : str, optional  Reynolds regime of the cylinder tables
    cg_construction : {"added-mass", "fixed-total"}  see the module docstring
    """
    if cg_construction not in CG_CONSTRUCTIONS:
        raise ValueError(f"cg_construction: {cg_construction!r}; valid: {CG_CONSTRUCTIONS}")
    entry = missile_entry(key)
    dims = _dimensions(entry)
    m = nominal_mass(key) if mass is None else mass
    c = jnp.asarray(cg_offset, dtype=float)
    frac = jnp.abs(c)
    if cg_construction == "added-mass":
        m_point = 2.0 * frac * m / (1.0 - 2.0 * frac)
        m_base = m
    else:
        m_point = 2.0 * frac * m
        m_base = m - m_point
    parts = _base_parts(entry, m_base)
    tip = jnp.stack([jnp.sign(c) * 0.5 * dims["length"], 0.0, 0.0])
    parts.append(Part(mass=m_point, cg=tip, inertia=jnp.zeros((3, 3))))
    props = build_mass_properties(parts)
    return Body(
        mass_properties=props,
        area=_reference_area(entry, dims),
        length=dims["length"],
        aero=aero_model(key, regime),
    )


def mass_properties_of(key: str, **kwargs) -> MassProperties:
    """Mass properties of missile ``key`` (see :func:`make_body` for the keywords)."""
    return make_body(key, **kwargs).mass_properties
