"""Sensitivities of trajectory outputs (report Section IV-B4), exact to the solver tolerance.

The report obtained Figs 4-2 .. 4-6 by rerunning trajectories with one parameter changed.
:func:`sensitivity` integrates the **forward sensitivity equations** alongside the state
instead (as CVODES does), with JAX supplying every Jacobian-vector product:

    dy/dt = f(t, y, p),   dS_i/dt = (df/dy) S_i + df/dp_i,   S_i(0) = dy0/dp_i,

for one tangent S_i = s_i dy/dp_i per parameter (scaled by s_i = |p_i|, or 1 where p_i = 0,
so that the tolerances mean the same for every parameter). Three things make the
derivatives those of the continuous solution, not of one discretisation of it:

1. **Error control on the tangents.** The step-size controller's norm is the largest of
   the RMS error of the state and of each tangent, so a step is accepted only when the
   sensitivities are as accurate as the state. (Differentiating through an adaptive
   solver whose steps are chosen for the state alone leaves O(h) errors wherever the
   Jacobian is rough: the piecewise-linear coefficient tables, the near-ground profiles
   with their infinite slope at z = 0. Measured on the 12-in pipe: up to 1e-2 relative
   at rtol 1e-10 that way, against < 1e-4 here.)
2. **Jumps across the wind field's discontinuities.** w jumps on the cylinders r = r1 and
   r = r0 about the moving centre (:func:`tmjax.wind_field.discontinuity_distances`). The
   integrator stops on each crossing and applies the jump of the tangents,
   S+ = S- + (f+ - f-) (dg/dp_i)/(dg/dt) with g the signed distance to the surface; without
   it every crossing would drop a term of the size of the jump in f.
3. **Events and maxima by the implicit-function theorem.** Impact outputs are evaluated
   through the impact map y -> y + f tau, tau = -z/(dz/dt), whose derivative carries
   dt*/dp = -(dz/dp)/(dz/dt). A smooth interior maximum is differentiated with its time
   held fixed (envelope theorem); a maximum at impact through the impact map; the height
   at the maximum speed adds (dz/dt) dt_m/dp with dt_m/dp = -(d rate/dp)/(d rate/dt).

Where an output is not differentiable the derivative is NaN and ``derivative_status``
says why: a maximum at a corner of its time history (``corner``), two separate peaks
within ``tie_tolerance`` of each other (``tie``: the maximum can switch peak), or an
impact at less than ``grazing_angle`` to the ground (``grazing``: dt*/dp ~ 1/sin).

``mode="reverse"`` instead differentiates the discrete solver by ``jax.jacrev`` through
the checkpointed loop: its cost scales with the number of outputs rather than
parameters, but its accuracy is that of the discretisation (about 1e-3 at rtol 1e-10,
no jump terms, no status checks). ``mode="auto"`` picks reverse only when the
parameters outnumber the outputs by more than 4 to 1.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from .api import OUTPUT_COLUMNS, _case_outputs, _monitors, build_model, padded_batches
from .cases import NUMERIC_FIELDS, normalise_cases
from .solve import STATUS_NAMES, MaxKind, SolverSettings, Status, integrate
from .sweep import centre_from_placement, placement_from_centre

__all__ = ["sensitivity", "finite_differences", "derivative_flags", "DERIVED_PARAMETERS", "SENSITIVITY_OUTPUTS", "case_sensitivities"]

#: Parameters that are not case columns but functions of them.
DERIVED_PARAMETERS = {
    "azimuth": "storm-centre azimuth of the release point [deg] (tmjax.sweep convention): "
               "rotating the centre about the release point, d/daz = (-y_tc0 d/dx_tc0 + "
               "x_tc0 d/dy_tc0) pi/180",
    "distance": "distance of the storm centre from the release point [m] at a fixed azimuth: "
                "d/dd = (x_tc0 d/dx_tc0 + y_tc0 d/dy_tc0) / d",
}
_MAXIMA = ("max_speed", "max_horizontal_speed", "max_height", "max_range")
_IMPACT = ("range", "impact_speed", "impact_horizontal_speed", "impact_vertical_speed",
           "impact_time", "x_impact", "y_impact")
#: Outputs that :func:`sensitivity` differentiates.
SENSITIVITY_OUTPUTS = _MAXIMA + ("height_at_max_speed",) + _IMPACT
_DEFAULT_OUTPUTS = ("max_speed", "range", "max_height", "impact_speed")
_FLAG_CORNER, _FLAG_TIE, _FLAG_GRAZING = 1, 2, 4
#: RK4 steps in s = sqrt(z) from the end of the adaptive integration to the ground.
_END_GAME_STEPS = 4
_FLAG_NAMES = {_FLAG_CORNER: "corner", _FLAG_TIE: "tie", _FLAG_GRAZING: "grazing"}


def _directions(params, wrt):
    """Tangent directions in case-field space, one per parameter of ``wrt``.

    Returns {field: (n,) tangent components} and the (n,) scales s_i (the tangent is
    s_i times the unit direction).
    """
    n = len(wrt)
    fields = {}
    scales = []
    for i, w in enumerate(wrt):
        if w == "azimuth":
            comps = {"xtc0": -params["ytc0"] * (jnp.pi / 180.0), "ytc0": params["xtc0"] * (jnp.pi / 180.0)}
            scale = jnp.asarray(1.0)
        elif w == "distance":
            d = jnp.sqrt(params["xtc0"] ** 2 + params["ytc0"] ** 2)
            safe = jnp.where(d > 0.0, d, 1.0)
            # at d = 0 the direction is undefined: take the report's (centre due north)
            comps = {"xtc0": jnp.where(d > 0.0, params["xtc0"] / safe, 0.0),
                     "ytc0": jnp.where(d > 0.0, params["ytc0"] / safe, 1.0)}
            scale = safe
        else:
            scale = jnp.where(params[w] != 0.0, jnp.abs(params[w]), 1.0)
            comps = {w: jnp.asarray(1.0)}
        scales.append(scale)
        for f, c in comps.items():
            fields.setdefault(f, [jnp.zeros(()) for _ in range(n)])
            fields[f][i] = fields[f][i] + c * scale
    return {f: jnp.stack(v) for f, v in fields.items()}, jnp.stack(scales)


def _zeros_for_none(tangent, primal, n):
    return jax.tree.map(
        lambda t, p: jnp.zeros((n,) + jnp.shape(p), jnp.result_type(p)) if t is None else t,
        tangent, primal, is_leaf=lambda x: x is None,
    )


def _where_tree(pred, a, b):
    return jax.tree.map(lambda x, y: jnp.where(pred, x, y), a, b)


def _rms_lanes(tree):
    """(n,) RMS over all leaves of a pytree whose leaves have a leading axis n."""
    leaves = jax.tree.leaves(tree)
    total = sum(jnp.sum(jnp.reshape(x, (x.shape[0], -1)) ** 2, axis=1) for x in leaves)
    size = sum(int(np.prod(x.shape[1:])) for x in leaves)
    return jnp.sqrt(total / size)


def _rms(tree):
    leaves = jax.tree.leaves(tree)
    return jnp.sqrt(sum(jnp.sum(x**2) for x in leaves) / sum(x.size for x in leaves))


def _error_norm(weight):
    """max(RMS error of the state, weight x RMS error of each tangent) (point 1 of the module doc).

    The controller scales every component by atol + rtol |y|; ``weight`` = rtol /
    tangent_tolerance makes the tangents' effective tolerance ``tangent_tolerance``.
    """
    def norm(err):
        primal, tangents = err
        return jnp.maximum(_rms(primal), weight * jnp.max(_rms_lanes(tangents)))

    return norm


def case_sensitivities(params: dict, group: dict, settings: SolverSettings, wrt: tuple,
                       impact_time_tolerance: float = 1e-8, tangent_tolerance: float = 1e-7):
    """Outputs and their derivatives for one case (traceable; vmapped by :func:`sensitivity`).

    Returns (values, derivs, diagnostics, status, steps): dicts over
    :data:`SENSITIVITY_OUTPUTS` of scalars and of (len(wrt),) derivatives in SI per unit
    of each parameter; the inputs of :func:`derivative_flags` (kinds of the maxima, their
    relative gap to the next separate peak, the sine of the impact angle); the trajectory
    status and its accepted steps.
    """
    n = len(wrt)
    directions, scales = _directions(params, wrt)
    base = {f: params[f] for f in directions}

    def build(sub):
        return build_model({**params, **sub}, group)

    model, y0 = build(base)
    dmodel, dy0 = jax.vmap(lambda e: eqx.filter_jvp(build, (base,), (e,))[1])(directions)
    dy0 = _zeros_for_none(dy0, y0, n)

    def field(t, y, m):
        return m.vector_field(t, y)

    def tangent_map(fn, y, dy):
        """vmap over lanes of the JVP of fn(y, model) with tangents (dy_i, dmodel_i)."""
        out = fn(y, model)
        d = jax.vmap(lambda a, b: eqx.filter_jvp(fn, (y, model), (a, b))[1])(dy, dmodel)
        return out, _zeros_for_none(d, out, n)

    def augmented_field(t, state, args):
        y, dy = state
        return tangent_map(lambda yy, mm: field(t, yy, mm), y, dy)

    monitors, companions, height = _monitors(model)

    def height_of(y, m):
        return m.reference_point(y).position[2]

    def saltation(t, state, j, side_before):
        """Jump of the tangents on a discontinuity surface g_j = 0 (point 2 of the module doc)."""
        y, dy = state
        ref = model.reference_point(y)
        xc, yc = model.tornado.xtc0 + model.tornado.utc * t, model.tornado.ytc0 + model.tornado.vtc * t
        radial = jnp.stack([ref.position[0] - xc, ref.position[1] - yc, 0.0 * xc])
        radial = radial / jnp.sqrt(jnp.sum(radial**2) + 1e-300)
        # evaluate f on each side of the surface: nudge the translated point radially
        delta = 1e-7 * model.tornado.r1 * jnp.where(side_before, 1.0, -1.0)
        def nudged(sign):
            return eqx.tree_at(lambda s: s.position, y, y.position + sign * delta * radial)
        f_before = field(t, nudged(1.0), model)
        f_after = field(t, nudged(-1.0), model)

        def g(tt, yy, mm):
            return mm.discontinuities(tt, yy)[jnp.minimum(j, 1)]

        _, g_rate = jax.jvp(lambda tt, yy: g(tt, yy, model), (t, y), (jnp.ones_like(t), f_before))
        _, dg = tangent_map(lambda yy, mm: g(t, yy, mm), y, dy)  # (n,)
        factor = dg / jnp.where(g_rate == 0.0, 1.0, g_rate)
        jump = jax.tree.map(lambda a, b: a - b, f_after, f_before)
        dy_new = jax.tree.map(lambda s, d: s + factor.reshape((-1,) + (1,) * d.ndim) * d[None], dy, jump)
        # switches past the first two are kinks: f is continuous there, no jump
        return (y, _where_tree(j < 2, dy_new, dy))

    sol = integrate(
        augmented_field,
        (y0, dy0),
        t_max=params["t_max"],
        settings=settings,
        height=lambda s: height(s[0]),
        monitors=lambda t, s: monitors(t, s[0]),
        companions=lambda t, s: companions(t, s[0]),
        norm=_error_norm(settings.rtol / max(tangent_tolerance, settings.rtol)),
        switches=lambda t, s: jnp.concatenate([model.discontinuities(t, s[0]), model.kinks(t, s[0])]),
        on_switch=saltation,
        record_states=True,
        impact_time_tolerance=impact_time_tolerance,
    )
    t_final = sol.t_final

    def impact_map(y, m):
        """State and time at z = 0 from a state just above it (point 3 of the module doc).

        The last stretch is integrated with the height's square root s = sqrt(z) as the
        independent variable (dy/ds = 2 s f / (dz/dt), dt/ds = 2 s / (dz/dt)): the inflow
        ~ sqrt(z) makes df/dy ~ 1/sqrt(z) there, which a linear extrapolation in t would
        integrate to half its value (a 1e-4 error of the impact velocity's derivatives,
        measured), while in s the right-hand side is smooth and classical RK4 is exact to
        far below the tolerance. Its derivative carries dt*/dp.
        """
        def rate(t, yy):
            f = field(t, yy, m)
            _, z_rate = jax.jvp(lambda q: height_of(q, m), (yy,), (f,))
            k = 2.0 / jnp.where(z_rate < 0.0, z_rate, -1.0)
            return k, jax.tree.map(lambda a: a * k, f)

        def step(carry, _):
            s, t, yy, ds = carry

            def rhs(ss, tt, q):  # d(t, y)/ds = s * rate
                k, f = rate(tt, q)
                return ss * k, jax.tree.map(lambda a: ss * a, f)

            def add(q, d, c):
                return jax.tree.map(lambda a, b: a + c * b, q, d)

            k1t, k1 = rhs(s, t, yy)
            k2t, k2 = rhs(s + 0.5 * ds, t + 0.5 * ds * k1t, add(yy, k1, 0.5 * ds))
            k3t, k3 = rhs(s + 0.5 * ds, t + 0.5 * ds * k2t, add(yy, k2, 0.5 * ds))
            k4t, k4 = rhs(s + ds, t + ds * k3t, add(yy, k3, ds))
            t_new = t + ds / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
            y_new = jax.tree.map(lambda a, b1, b2, b3, b4: a + ds / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
                                 yy, k1, k2, k3, k4)
            return (s + ds, t_new, y_new, ds), None

        z = height_of(y, m)
        above = z > 0.0
        s0 = jnp.sqrt(jnp.where(above, z, 1.0))
        ds = -s0 / _END_GAME_STEPS
        (_, t_hit, y_hit, _), _ = jax.lax.scan(step, (s0, t_final, y, ds), None, length=_END_GAME_STEPS)
        # a state on (or by rounding just below) the ground, as left by a located root: the
        # Newton step, exact to first order there
        f = field(t_final, y, m)
        _, z_rate = jax.jvp(lambda q: height_of(q, m), (y,), (f,))
        tau = -z / jnp.where(z_rate == 0.0, -1.0, z_rate)
        y_newton = jax.tree.map(lambda a, b: a + b * tau, y, f)
        return _where_tree(above, y_hit, y_newton), jnp.where(above, t_hit, t_final + tau)

    def impact_outputs(y, m):
        ys, ts = impact_map(y, m)
        ref = m.reference_point(ys)
        v, x = ref.velocity, ref.position
        return jnp.stack([
            jnp.sqrt(x[0] ** 2 + x[1] ** 2 + 1e-300),
            jnp.sqrt(jnp.sum(v * v)),
            jnp.sqrt(v[0] ** 2 + v[1] ** 2 + 1e-300),
            v[2],
            ts,
            x[0],
            x[1],
        ])

    y_f, dy_f = sol.y_final
    impact_values, impact_derivs = tangent_map(impact_outputs, y_f, dy_f)  # (7,), (n, 7)

    def model_monitors(t, y, m):
        return _monitors(m)[0](t, y)

    values, derivs = {}, {}
    def monitor_rate(t, y, m, idx):
        """d monitor_idx / dt along the flow."""
        return jax.jvp(lambda tt, yy: model_monitors(tt, yy, m)[idx], (t, y), (jnp.ones_like(t), field(t, y, m)))[1]

    for idx, name in enumerate(_MAXIMA):
        y_k = jax.tree.map(lambda x: x[idx], sol.state_at_max[0])
        dy_k = jax.tree.map(lambda x: x[idx], sol.state_at_max[1])
        t_k = sol.argmax_time[idx]
        kind = sol.max_kind[idx]
        _, d_interior = tangent_map(lambda yy, mm: model_monitors(t_k, yy, mm)[idx], y_k, dy_k)
        # The vertex t_k is the interpolant's (parabolic refinement), off the true maximiser
        # t* by dt = -rate / rate_rate; the envelope derivative at t* is d_interior + (d
        # rate / dp) (t* - t_k) to first order (measured: 3e-3 relative on a near-ground
        # maximum of a 3-DOF case without it).
        rate = monitor_rate(t_k, y_k, model, idx)
        _, d_rate_k = tangent_map(lambda yy, mm: monitor_rate(t_k, yy, mm, idx), y_k, dy_k)
        _, rate_rate_k = jax.jvp(lambda tt, yy: monitor_rate(tt, yy, model, idx), (t_k, y_k),
                                 (jnp.ones_like(t_k), field(t_k, y_k, model)))
        shift = -rate / jnp.where(rate_rate_k < 0.0, rate_rate_k, -jnp.inf)
        d_interior = jnp.where(kind == MaxKind.VERTEX, d_interior + d_rate_k * shift, d_interior)
        _, d_end = tangent_map(lambda yy, mm: model_monitors(t_final, impact_map(yy, mm)[0], mm)[idx], y_k, dy_k)
        values[name] = sol.maxima[idx]
        derivs[name] = jnp.where(kind == MaxKind.END, d_end, d_interior)

    # height at the maximum speed: its time moves with the parameters
    y_s = jax.tree.map(lambda x: x[0], sol.state_at_max[0])
    dy_s = jax.tree.map(lambda x: x[0], sol.state_at_max[1])
    t_s = sol.argmax_time[0]

    def speed_rate(t, y, m):
        return jax.jvp(lambda tt, yy: model_monitors(tt, yy, m)[0], (t, y), (jnp.ones_like(t), field(t, y, m)))[1]

    _, d_rate = tangent_map(lambda yy, mm: speed_rate(t_s, yy, mm), y_s, dy_s)
    _, rate_rate = jax.jvp(lambda tt, yy: speed_rate(tt, yy, model), (t_s, y_s), (jnp.ones_like(t_s), field(t_s, y_s, model)))
    dt_max = -d_rate / jnp.where(rate_rate == 0.0, -1.0, rate_rate)
    z_s, d_z = tangent_map(height_of, y_s, dy_s)
    _, z_rate = jax.jvp(lambda yy: height_of(yy, model), (y_s,), (field(t_s, y_s, model),))
    kind_s = sol.max_kind[0]
    values["height_at_max_speed"] = sol.at_max[0, 0]
    derivs["height_at_max_speed"] = jnp.where(
        kind_s == MaxKind.END, 0.0, jnp.where(kind_s == MaxKind.START, d_z, d_z + z_rate * dt_max))

    for idx, name in enumerate(_IMPACT):
        values[name] = impact_values[idx]
        derivs[name] = impact_derivs[:, idx]
    derivs = {k: v / scales for k, v in derivs.items()}
    diagnostics = dict(
        max_kind=sol.max_kind,
        gap=(sol.maxima - sol.second_peak) / jnp.maximum(jnp.abs(sol.maxima), 1e-300),
        impact_sine=jnp.abs(impact_values[3]) / jnp.maximum(impact_values[1], 1e-300),
    )
    return values, derivs, diagnostics, sol.status, sol.accepted


def derivative_flags(diagnostics, tie_tolerance: float = 1e-4, grazing_angle_deg: float = 1.0) -> dict:
    """Non-differentiability flags per output from :func:`case_sensitivities`' diagnostics.

    NumPy arrays, batched along a leading axis or not. A maximum is a ``corner`` if it
    lies where the step was cut at a discontinuity (MaxKind.SAMPLE), a ``tie`` if another
    separate peak is within ``tie_tolerance`` (relative); impact outputs, and speed/range
    maxima at the impact, are ``grazing`` below ``grazing_angle_deg``. Computed on the
    host, so that changing a threshold does not recompile.
    """
    kind = np.asarray(diagnostics["max_kind"])
    gap = np.asarray(diagnostics["gap"])
    grazing = np.asarray(diagnostics["impact_sine"]) < np.sin(np.radians(grazing_angle_deg))
    flags = {}
    for idx, name in enumerate(_MAXIMA):
        at_impact = (kind[..., idx] == MaxKind.END) & grazing & (name != "max_height")
        flags[name] = (np.where(kind[..., idx] == MaxKind.SAMPLE, _FLAG_CORNER, 0)
                       | np.where(gap[..., idx] < tie_tolerance, _FLAG_TIE, 0)
                       | np.where(at_impact, _FLAG_GRAZING, 0))
    flags["height_at_max_speed"] = flags["max_speed"] & (_FLAG_CORNER | _FLAG_TIE)
    for name in _IMPACT:
        flags[name] = np.where(grazing, _FLAG_GRAZING, 0)
    return flags


@lru_cache(maxsize=32)
def _compiled_forward(group_items, settings, wrt, options):
    group = dict(group_items)
    fn = lambda p: case_sensitivities(p, group, settings, wrt, **dict(options))  # noqa: E731
    return jax.jit(jax.vmap(fn))


def _reverse_fields(wrt):
    return tuple(dict.fromkeys([w for w in wrt if w in NUMERIC_FIELDS]
                               + (["xtc0", "ytc0"] if {"azimuth", "distance"} & set(wrt) else [])))


@lru_cache(maxsize=32)
def _compiled_reverse(group_items, settings, outputs, wrt):
    group = dict(group_items)
    fields = _reverse_fields(wrt)

    def one(params):
        def f(sub):
            out = _case_outputs({**params, **sub}, group, settings)
            return jnp.stack([out[k] for k in outputs]), (out["status"], out["steps"])

        sub0 = {k: params[k] for k in fields}
        vals, (status, steps) = f(sub0)
        jac = jax.jacrev(lambda s: f(s)[0])(sub0)
        per = []
        for w in wrt:
            if w == "azimuth":
                per.append((-params["ytc0"] * jac["xtc0"] + params["xtc0"] * jac["ytc0"]) * (jnp.pi / 180.0))
            elif w == "distance":
                d = jnp.sqrt(params["xtc0"] ** 2 + params["ytc0"] ** 2)
                per.append((params["xtc0"] * jac["xtc0"] + params["ytc0"] * jac["ytc0"]) / jnp.where(d > 0.0, d, 1.0))
            else:
                per.append(jac[w])
        derivs = jnp.stack(per, axis=-1)  # (outputs, n)
        # reverse mode differentiates the discrete solver: no flag checks (module docstring)
        n_max = len(_MAXIMA)
        diagnostics = dict(max_kind=jnp.full(n_max, MaxKind.VERTEX), gap=jnp.full(n_max, jnp.inf),
                           impact_sine=jnp.asarray(1.0))
        return ({k: vals[i] for i, k in enumerate(outputs)},
                {k: derivs[i] for i, k in enumerate(outputs)}, diagnostics, status, steps)

    return jax.jit(jax.vmap(one))


def sensitivity(cases, outputs=_DEFAULT_OUTPUTS, wrt=("vmax", "r1", "utc", "z0"), *,
                settings: SolverSettings | None = None, chunk_size: int = 8, mode: str = "forward",
                tie_tolerance: float = 1e-4, grazing_angle_deg: float = 1.0,
                tangent_tolerance: float = 1e-7, impact_time_tolerance: float = 1e-8) -> pd.DataFrame:
    """Derivatives of ``outputs`` with respect to ``wrt`` for every case.

    Parameters
    ----------
    cases : as for :func:`tmjax.simulate`
    outputs : names from :data:`SENSITIVITY_OUTPUTS`
    wrt : numeric case fields (SI; angles in degrees; including the tornado's ``latitude``,
        ``nu0``, ``alpha``, ``beta``) and/or derived parameters (:data:`DERIVED_PARAMETERS`)
    settings : solver settings (default rtol = atol = 1e-10); the loop is always "lax"
        for forward mode and "checkpointed" for reverse mode
    mode : "forward" (error-controlled forward sensitivities, the default), "reverse"
        (jax.jacrev through the discrete solver) or "auto" (see the module docstring)
    tie_tolerance : relative gap between two separate peaks below which a maximum's
        derivative is reported as not defined
    grazing_angle_deg : impact angle below which impact derivatives are not reported
    tangent_tolerance : relative (and absolute, in state units per scaled parameter)
        tolerance on the tangents (forward mode)
    impact_time_tolerance : [s] the flight ends by a Newton step to z = 0 once the time
        to impact is below this and the last stretch to z = 0 is integrated in s = sqrt(z)
        (forward mode; the near-ground inflow ~ sqrt(z) makes the tangents' steps shrink
        geometrically as z -> 0). Measured effect on the impact derivatives: 5e-8
        relative at the default, 2e-6 at 1e-6 s

    Returns
    -------
    DataFrame: the inputs, the outputs, ``d_<output>_d_<param>`` (SI per SI unit; per degree
    for angles) and the elasticities ``e_<output>_<param>`` = d ln y / d ln x (NaN where x
    or y is 0), ``status`` (of the trajectory) and ``derivative_status`` ("ok", or
    "<output>: corner|tie|grazing; ..." listing the derivatives set to NaN). Units are in
    ``df.attrs["units"]``.
    """
    outputs = tuple(outputs)
    wrt = tuple(wrt)
    for o in outputs:
        if o not in SENSITIVITY_OUTPUTS:
            raise ValueError(f"outputs: {o!r} cannot be differentiated; valid: {list(SENSITIVITY_OUTPUTS)}")
    for w in wrt:
        if w not in NUMERIC_FIELDS and w not in DERIVED_PARAMETERS:
            raise ValueError(f"wrt: {w!r} is not a numeric case field; valid: {list(NUMERIC_FIELDS) + list(DERIVED_PARAMETERS)}")
    if not wrt or not outputs:
        raise ValueError("outputs and wrt must not be empty")
    if mode not in ("forward", "reverse", "auto"):
        raise ValueError(f"mode: {mode!r}; valid: ['forward', 'reverse', 'auto']")
    if mode == "auto":
        mode = "reverse" if len(wrt) > 4 * len(outputs) else "forward"
    settings = settings or SolverSettings(rtol=1e-10, atol=1e-10)
    loop = "lax" if mode == "forward" else "checkpointed"
    settings = dataclasses.replace(settings, loop=loop) if settings.loop != loop else settings
    frame = normalise_cases(cases)
    n = len(frame)
    values = {o: np.full(n, np.nan) for o in outputs}
    derivs = {o: np.full((n, len(wrt)), np.nan) for o in outputs}
    flags = {o: np.zeros(n, dtype=int) for o in outputs}
    status = np.full(n, Status.INVALID)
    steps = np.zeros(n, dtype=int)
    for group, target, batch, m in padded_batches(frame, chunk_size):
        key = tuple(sorted(group.items()))
        if mode == "forward":
            options = (("tangent_tolerance", float(tangent_tolerance)),
                       ("impact_time_tolerance", float(impact_time_tolerance)))
            fn = _compiled_forward(key, settings, wrt, options)
        else:
            fn = _compiled_reverse(key, settings, outputs, wrt)
        vals, ders, diag, st, nsteps = jax.device_get(fn(batch))
        flg = derivative_flags(diag, tie_tolerance, grazing_angle_deg)
        status[target] = np.asarray(st)[:m]
        steps[target] = np.asarray(nsteps)[:m]
        for o in outputs:
            values[o][target] = np.asarray(vals[o])[:m]
            derivs[o][target] = np.asarray(ders[o])[:m]
            flags[o][target] = np.asarray(flg[o])[:m]
    ok = status == Status.OK
    units = dict(OUTPUT_COLUMNS)
    cols = {o: np.where(ok, values[o], np.nan) for o in outputs}
    for o in outputs:
        for j, w in enumerate(wrt):
            d = np.where(ok & (flags[o] == 0), derivs[o][:, j], np.nan)
            cols[f"d_{o}_d_{w}"] = d
            if w == "azimuth":
                x = np.full(n, np.nan)  # an angle's origin is arbitrary: no elasticity
            elif w == "distance":
                x = np.hypot(frame["xtc0"].to_numpy(float), frame["ytc0"].to_numpy(float))
            else:
                x = frame[w].to_numpy(float)
            with np.errstate(divide="ignore", invalid="ignore"):
                cols[f"e_{o}_{w}"] = np.where((x != 0) & (cols[o] != 0), d * x / cols[o], np.nan)
            per = {"azimuth": "deg", "distance": "m"}.get(w) or _unit(w)
            units[f"d_{o}_d_{w}"] = f"{OUTPUT_COLUMNS[o]} per {per}"
            units[f"e_{o}_{w}"] = "-"
    cols["status"] = [STATUS_NAMES[int(s)] for s in status]
    cols["steps"] = steps
    units["steps"] = "-"
    notes = []
    for i in range(n):
        bad = [f"{o}: {name}" for o in outputs for bit, name in _FLAG_NAMES.items() if flags[o][i] & bit]
        notes.append("; ".join(bad) if bad else ("ok" if ok[i] else "-"))
    cols["derivative_status"] = notes
    df = pd.concat([frame, pd.DataFrame(cols, index=frame.index)], axis=1)
    df.attrs["units"] = units
    return df


def _unit(field):
    from .cases import FIELD_BY_NAME

    return FIELD_BY_NAME[field].unit


def _perturbed(case: dict, param: str, h: float) -> dict:
    """The case with ``param`` moved by h (derived placement parameters included)."""
    if param in DERIVED_PARAMETERS:
        az, d = placement_from_centre(case["xtc0"], case["ytc0"])
        az, d = (az + h, d) if param == "azimuth" else (az, d + h)
        x, y = centre_from_placement(az, d)
        return {**case, "xtc0": float(x), "ytc0": float(y)}
    return {**case, param: case[param] + h}


def _fd_step(case: dict, param: str, relative: float) -> float:
    if param == "azimuth":
        return 100.0 * relative  # deg
    if param == "distance":
        return relative * float(np.hypot(case["xtc0"], case["ytc0"]))
    return relative * (abs(case[param]) if case[param] != 0 else 1.0)


def finite_differences(cases, outputs=_DEFAULT_OUTPUTS, wrt=("vmax", "r1", "utc", "z0"), *,
                       settings: SolverSettings | None = None, relative_step: float = 1e-3,
                       extrapolate: bool = True, chunk_size: int = 64) -> pd.DataFrame:
    """Central finite differences of :func:`tmjax.simulate` (a reference for :func:`sensitivity`).

    Step h = relative_step x |p| (relative_step where p = 0; 100 x relative_step degrees
    for the azimuth). With ``extrapolate`` (default) the quotients at h and h/10 are
    combined by Richardson extrapolation, D = D(h/10) + (D(h/10) - D(h))/99, which removes
    the O(h^2) truncation error while the steps stay large enough for the solver's noise
    (measured on the 6-DOF pipe at rtol 1e-12: the plain quotient of a yaw derivative moves
    by 2e-4 between h = 1e-4 |p| and 1e-5 |p|; on other cases the quotient at 1e-5 |p|
    scatters by percents from primal noise, while the extrapolated value at 1e-3 / 1e-4
    agrees with the forward sensitivities to ~1e-5). Default settings rtol = atol = 1e-12
    with dtmin 1e-15 (the error controller crosses the jump of w at r = r1 only with steps
    ~1e-12 s). Every perturbation runs in one batch. Returns one row per case with
    ``d_<output>_d_<param>`` (NaN where a perturbed run failed) and ``status`` ("ok" if
    all runs succeeded).
    """
    from .api import simulate

    settings = settings or SolverSettings(rtol=1e-12, atol=1e-12, dtmin=1e-15)
    frame = normalise_cases(cases)
    factors = (1.0, 0.1) if extrapolate else (1.0,)
    runs, steps = [], []
    for _, row in frame.iterrows():
        case = row.to_dict()
        for w in wrt:
            for f in factors:
                h = _fd_step(case, w, relative_step * f)
                runs += [_perturbed(case, w, h), _perturbed(case, w, -h)]
                steps.append(h)
    df = simulate(runs, settings=settings, chunk_size=chunk_size)
    shape = (len(frame), len(wrt), len(factors), 2)
    ok = (df["status"].to_numpy() == "ok").reshape(shape).all(axis=(2, 3))
    cols = {}
    for o in outputs:
        v = df[o].to_numpy(float).reshape(shape)
        q = (v[..., 0] - v[..., 1]) / (2.0 * np.asarray(steps).reshape(shape[:3]))
        d = q[..., 1] + (q[..., 1] - q[..., 0]) / 99.0 if extrapolate else q[..., 0]
        for j, w in enumerate(wrt):
            cols[f"d_{o}_d_{w}"] = np.where(ok[:, j], d[:, j], np.nan)
    cols["status"] = np.where(ok.all(axis=1), "ok", "failed")
    return pd.concat([frame, pd.DataFrame(cols, index=frame.index)], axis=1)
