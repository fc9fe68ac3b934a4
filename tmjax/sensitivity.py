"""Sensitivities of trajectory outputs by automatic differentiation (report Section IV-B4).

The report obtained Figs 4-2 .. 4-6 by rerunning trajectories with one parameter changed;
:func:`sensitivity` differentiates through the solve instead (forward mode, ``jax.jacfwd``,
one tangent per parameter, vmapped over the cases of a chunk).

Accuracy (measured, tests/test_engine.py): the derivatives are those of the discrete
adaptive solution. For smooth outputs of the 3-DOF model they agree with central finite
differences to ~1e-6; 6-DOF derivatives carry up to ~1 % error at rtol 1e-10, because the
coefficient tables are piecewise linear in attitude and the near-ground inflow has an
infinite slope (the step-size control acts on the state, not on its sensitivities). Use
tight tolerances (the default here is rtol = atol = 1e-10) and check critical numbers by
finite differences.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pandas as pd

from .api import _case_outputs, padded_batches
from .cases import NUMERIC_FIELDS, normalise_cases
from .solve import STATUS_NAMES, SolverSettings, Status

__all__ = ["sensitivity", "DERIVED_PARAMETERS"]

#: Parameters that are not case columns but functions of them.
DERIVED_PARAMETERS = {
    "azimuth": "storm-centre azimuth of the release point [deg] (tmjax.sweep convention): "
               "d/daz = -y_tc0 d/dx_tc0 + x_tc0 d/dy_tc0, per degree",
}
_DEFAULT_OUTPUTS = ("max_speed", "range", "max_height", "impact_speed")


def _compiled(group_items, settings, outputs, wrt_fields):
    group = dict(group_items)

    def one(params):
        def f(sub):
            return {k: _case_outputs({**params, **sub}, group, settings)[k] for k in outputs + ("status",)}

        sub0 = {k: params[k] for k in wrt_fields}
        values = f(sub0)
        jac = jax.jacfwd(lambda s: {k: v for k, v in f(s).items() if k != "status"})(sub0)
        return values, jac

    return jax.jit(jax.vmap(one))


def sensitivity(cases, outputs=_DEFAULT_OUTPUTS, wrt=("vmax", "r1", "utc", "z0"), *,
                settings: SolverSettings | None = None, chunk_size: int = 8) -> pd.DataFrame:
    """Derivatives of ``outputs`` with respect to ``wrt`` for every case.

    Parameters
    ----------
    cases : as for :func:`tmjax.simulate`
    outputs : output names (see ``tmjax.OUTPUT_COLUMNS``)
    wrt : numeric case fields (SI; angles in degrees) and/or derived parameters
        (:data:`DERIVED_PARAMETERS`)

    Returns
    -------
    DataFrame: the inputs, the outputs, ``d_<output>_d_<param>`` (SI per SI unit) and the
    elasticities ``e_<output>_<param>`` = d ln y / d ln x (NaN where x or y is 0), and
    ``status``.
    """
    outputs = tuple(outputs)
    wrt = tuple(wrt)
    for w in wrt:
        if w not in NUMERIC_FIELDS and w not in DERIVED_PARAMETERS:
            raise ValueError(f"wrt: {w!r} is not a numeric case field; valid: {list(NUMERIC_FIELDS) + list(DERIVED_PARAMETERS)}")
    settings = settings or SolverSettings(rtol=1e-10, atol=1e-10)
    settings = dataclasses.replace(settings, loop="lax") if settings.loop != "lax" else settings
    frame = normalise_cases(cases)
    fields = tuple(dict.fromkeys([w for w in wrt if w in NUMERIC_FIELDS]
                                 + (["xtc0", "ytc0"] if "azimuth" in wrt else [])))
    n = len(frame)
    values = {o: np.full(n, np.nan) for o in outputs}
    derivs = {(o, f): np.full(n, np.nan) for o in outputs for f in fields}
    status = np.full(n, Status.INVALID)
    for group, target, batch, m in padded_batches(frame, chunk_size):
        fn = _compiled(tuple(sorted(group.items())), settings, outputs, fields)
        vals, jac = jax.device_get(fn(batch))
        status[target] = np.asarray(vals["status"])[:m]
        for o in outputs:
            values[o][target] = np.asarray(vals[o])[:m]
            for f in fields:
                derivs[(o, f)][target] = np.asarray(jac[o][f])[:m]
    df = frame.copy()
    ok = status == Status.OK
    for o in outputs:
        df[o] = np.where(ok, values[o], np.nan)
    for o in outputs:
        for w in wrt:
            if w == "azimuth":
                d = (-frame["ytc0"].to_numpy() * derivs[(o, "xtc0")]
                     + frame["xtc0"].to_numpy() * derivs[(o, "ytc0")]) * np.pi / 180.0
                x = np.full(n, np.nan)
            else:
                d = derivs[(o, w)]
                x = frame[w].to_numpy(float)
            d = np.where(ok, d, np.nan)
            df[f"d_{o}_d_{w}"] = d
            with np.errstate(divide="ignore", invalid="ignore"):
                df[f"e_{o}_{w}"] = np.where((x != 0) & (df[o].to_numpy() != 0), d * x / df[o].to_numpy(), np.nan)
    df["status"] = [STATUS_NAMES[int(s)] for s in status]
    return df
