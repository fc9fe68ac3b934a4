"""Trajectories that end on a plant target or the ground: the queue program with the
clearance event (:mod:`tmjax.risk.targets`).

This is :func:`tmjax.simulate` with one difference: the height function handed to the
solver's ground event is the clearance min(z, distance to each target) of the body
reference point in site coordinates, instead of its height z. Everything else is the
engine as it is: ``tmjax.api``'s queue program (the models, monitors, flat-state
:class:`tmjax.solver.stepper.Stepper` and the continuous-batching queue of
:func:`tmjax.solver.ensemble.solve_queue`) given the clearance as its ``event`` and the
impact records as its ``outputs``, and its job loop over the groups, chunks and threads
(:func:`tmjax.api.run_queues`), the stored compiled programs. The solver is not
changed. Because the queue's arithmetic does not depend on the lane, the chunk or the
thread (docs/solver.md, "Reproducibility"), results are bit-identical for any chunking
and thread count, for one ``vector_width``.

A case is a normal case row (release point at the case's origin, :mod:`tmjax.cases`)
plus the release point's site position ``site_x``, ``site_y`` [m]: the event and the
impact record are evaluated at site position = case position + (site_x, site_y, 0).
"""

from __future__ import annotations

from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from .._compile_cache import compiled_program
from ..api import (
    OUTPUT_COLUMNS,
    case_queue_program,
    default_threads,
    run_queues,
    trajectory_outputs,
)
from ..cases import NUMERIC_FIELDS, normalise_cases
from ..dynamics import SixDof
from ..missiles import nominal_mass
from ..rigid_body import rotation_matrix
from ..solver.settings import STATUS_NAMES, SolverSettings, Status
from .targets import Layout, clearance, impact_record

__all__ = ["simulate_targets", "SITE_FIELDS", "MARGIN_FIELD", "TARGET_COLUMNS"]

#: Extra numeric case columns: the release point in site coordinates [m].
SITE_FIELDS = ("site_x", "site_y")
#: Optional extra case column [m]: every target inflated by this radius for the case (the
#: body's bounding radius for the upper bound of docs/risk.md; 0, the default: the body
#: reference point's contact, as without the column)
MARGIN_FIELD = "target_margin"
_EXTRA = (*SITE_FIELDS, MARGIN_FIELD)
#: Output columns added to :data:`tmjax.OUTPUT_COLUMNS` and their units.
TARGET_COLUMNS = {
    "target": "-",
    "face": "-",
    "site_x_impact": "m",
    "site_y_impact": "m",
    "z_impact": "m",
    "vx_impact": "m/s",
    "vy_impact": "m/s",
    "vz_impact": "m/s",
    "normal_x": "-",
    "normal_y": "-",
    "normal_z": "-",
    "normal_speed": "m/s",
    "tangential_speed": "m/s",
    "impact_angle": "deg",
    "axis_angle": "deg",
    "mass": "kg",
    "momentum": "kg*m/s",
    "normal_momentum": "kg*m/s",
    "kinetic_energy": "J",
}
_INTEGER = ("target", "face")


def _site(params):
    return jnp.stack([params["site_x"], params["site_y"], 0.0 * params["site_x"]])


def _clearance_event(layout: Layout):
    """The flight's end for :func:`tmjax.api._stepper`: the clearance of the body's
    reference point to the ground and every target (min of z and the signed distances)."""

    def event(model, params):
        site, margin = _site(params), params[MARGIN_FIELD]
        return lambda y: clearance(layout, model.reference_point(y).position + site, margin)

    return event


def _mass(model, params, group):
    if isinstance(model, SixDof):
        return model.body.mass_properties.mass
    # 3-DOF: the case's mass, NaN = the catalogue weight (tmjax.cases)
    return jnp.where(jnp.isnan(params["mass"]), nominal_mass(group["missile"]), params["mass"])


def _target_outputs(model, sol, params, group, layout):
    out = trajectory_outputs(model, sol)
    ref = model.reference_point(sol.y_final)
    x = ref.position + _site(params)
    axis = rotation_matrix(sol.y_final.quaternion)[:, 0] if isinstance(model, SixDof) else None
    mass = _mass(model, params, group)
    out.update(impact_record(layout, x, ref.velocity, axis, mass, params[MARGIN_FIELD]))
    out.update(
        site_x_impact=x[0],
        site_y_impact=x[1],
        z_impact=x[2],
        vx_impact=ref.velocity[0],
        vy_impact=ref.velocity[1],
        vz_impact=ref.velocity[2],
        mass=mass + 0.0 * x[0],
    )
    return out


def _queue_program(group: dict, settings: SolverSettings, layout: Layout):
    """(params (Q,), n_valid) -> (outputs (Q,), iterations): ``tmjax.api``'s queue program
    with the clearance event and the impact records."""
    return case_queue_program(
        group,
        settings,
        event=_clearance_event(layout),
        outputs=lambda model, sol, p: _target_outputs(model, sol, p, group, layout),
    )


@lru_cache(maxsize=32)
def _compiled(group_items: tuple, settings: SolverSettings, queue: int, layout: Layout):
    fields = NUMERIC_FIELDS + _EXTRA
    specs = (
        {k: jax.ShapeDtypeStruct((queue,), jnp.float64) for k in fields},
        jax.ShapeDtypeStruct((), jnp.int32),
    )
    return compiled_program(
        "risk-queue",
        (group_items, settings, queue, layout),
        _queue_program(dict(group_items), settings, layout),
        *specs,
    )


def simulate_targets(
    cases: pd.DataFrame,
    layout: Layout,
    *,
    settings: SolverSettings | None = None,
    chunk_size: int = 2048,
    threads: int | None = None,
    progress=None,
) -> pd.DataFrame:
    """Run every case to its first contact with a target of ``layout`` or the ground.

    Parameters
    ----------
    cases : DataFrame
        Case columns of :mod:`tmjax.cases` (validated as by :func:`tmjax.simulate`) plus
        ``site_x``, ``site_y`` [m], the release point in site coordinates, optionally
        ``target_margin`` [m] (>= 0; default 0: :data:`MARGIN_FIELD`); other columns are
        carried through.
    layout : :class:`tmjax.risk.targets.Layout`
    settings, chunk_size, threads, progress : as :func:`tmjax.simulate`

    Returns
    -------
    DataFrame: the input columns, :data:`tmjax.OUTPUT_COLUMNS` and :data:`TARGET_COLUMNS`
    (``target`` = index in the layout, -1 ground; ``face`` index into the target's faces;
    ``target_name``, ``face_name`` as strings). Failed cases (status not "ok") have NaN
    outputs and target -2.
    """
    settings = settings or SolverSettings()
    missing = [k for k in SITE_FIELDS if k not in cases.columns]
    if missing:
        raise ValueError(
            f"simulate_targets: missing column(s) {missing} (release point, site coordinates [m])"
        )
    site = {k: cases[k].to_numpy(float) for k in SITE_FIELDS}
    site[MARGIN_FIELD] = (
        cases[MARGIN_FIELD].to_numpy(float) if MARGIN_FIELD in cases else np.zeros(len(cases))
    )
    for k, v in site.items():
        if not np.all(np.isfinite(v)):
            raise ValueError(f"column {k!r}: every value must be finite")
    if np.any(site[MARGIN_FIELD] < 0.0):
        raise ValueError(f"column {MARGIN_FIELD!r}: every value must be >= 0 m")
    case_cols = [c for c in cases.columns if c in _case_columns()]
    frame = normalise_cases(cases[case_cols].reset_index(drop=True))
    for k, v in site.items():
        frame[k] = v
    threads = default_threads() if threads is None else threads
    names = [n for n in {**OUTPUT_COLUMNS, **TARGET_COLUMNS} if n != "status"]
    results, status, _ = run_queues(
        frame,
        lambda key, queue: _compiled(key, settings, queue, layout),
        names,
        settings=settings,
        chunk_size=chunk_size,
        threads=threads,
        progress=progress,
        extra=_EXTRA,
    )
    df = cases.reset_index(drop=True).copy()
    failed = status != Status.OK
    for name, values in results.items():
        df[name] = values
    for name in _INTEGER:
        df[name] = np.where(failed, -2, np.nan_to_num(df[name].to_numpy(), nan=-2)).astype(int)
    df["status"] = [STATUS_NAMES[int(s)] for s in status]
    df["target_name"] = [
        "(failed)" if t == -2 else layout.names[t] if t >= 0 else "ground" for t in df["target"]
    ]
    df["face_name"] = [
        "(failed)" if t == -2 else layout.face_label(t, f)
        for t, f in zip(df["target"], df["face"], strict=True)
    ]
    df.attrs["units"] = {
        **OUTPUT_COLUMNS,
        **TARGET_COLUMNS,
        "site_x": "m",
        "site_y": "m",
        MARGIN_FIELD: "m",
    }
    return df


@lru_cache(maxsize=1)
def _case_columns() -> frozenset:
    from ..cases import FIELDS

    return frozenset(f.name for f in FIELDS)
