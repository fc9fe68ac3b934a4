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
   sensitivities are as accurate as the state. (Tangents that ride on steps chosen for
   the state alone, CVODES' ``errconS = False``, ``tangent_tolerance=None``, carry O(h)
   errors wherever the Jacobian is rough: the piecewise-linear coefficient tables, the
   near-ground profiles with their infinite slope at z = 0. Measured on 3 random 12-in
   pipes at rtol 1e-10: median 8e-4 relative, 21 % of the pairs within 1e-4, and 47 %
   at best when accepted steps were also cut to end within 1e-7 s past every table kink;
   with tangents controlled to 1e-7, 98.6 %.) At the coefficient tables' kinks df/dy
   jumps, and a step across one is O(h) wrong for the tangents wherever the kink lies in
   it (Tsit5's weights of the stages at c = 1 are large): such a step is retried to end
   ``_KINK_GAP`` before the kink, the state hops across it and the solver restarts
   (:class:`_TangentStepper`). Without the hops the error control cut the steps at every
   kink instead (2-3x the steps; a random car's steps even collapsed approaching one).
2. **Jumps across the wind field's discontinuities.** w jumps on the cylinders r = r1 and
   r = r0 about the moving centre (:func:`tmjax.wind_field.discontinuity_distances`). The
   integrator stops on each crossing and applies the jump of the tangents,
   S+ = S- + (f+ - f-) (dg/dp_i)/(dg/dt) with g the signed distance to the surface; without
   it every crossing would drop a term of the size of the jump in f.
3. **Events and maxima by the implicit-function theorem.** Impact outputs are evaluated
   through the impact map from a state just above the ground to z = 0 (RK4 in
   s = sqrt(z), or a Newton step y -> y + f tau, tau = -z/(dz/dt)), whose derivative
   carries dt*/dp = -(dz/dp)/(dz/dt). A smooth interior maximum is differentiated with its time
   held fixed (envelope theorem); a maximum at impact through the impact map; the height
   at the maximum speed adds (dz/dt) dt_m/dp with dt_m/dp = -(d rate/dp)/(d rate/dt).

Where an output is not differentiable the derivative is NaN and ``derivative_status``
says why: a maximum at a corner of its time history (``corner``), two separate peaks
within ``tie_tolerance`` of each other (``tie``: the maximum can switch peak), or an
impact at less than ``grazing_angle`` to the ground (``grazing``: dt*/dp ~ 1/sin).

**Cost** (``benchmarks/gradient_cost.py``, docs/sensitivity.md). The tangents ride with
the state in one array Y (n + 1, d) (row 0 the state flattened, rows 1..n the tangents),
so that every stage sum, error norm and per-lane selection of the loop is one operation
instead of one per state leaf and tangent; every stage's Jacobian-vector products are one
linearisation with the n directions batched (``vmap`` of ``jvp`` over unbatched primals:
the primal part is not repeated per direction). :class:`_TangentStepper` runs the events
mode of the solver core on the primal row's interpolant: the samples, the ground and
switch bisections and the maxima's refinement see y only (d numbers, not d (n + 1)); the
full interpolant is evaluated only where a state is kept (a cut, the maxima); the
searches and the state reset run only in steps that need them. A table kink costs two
attempted steps: the one that finds it (located on its interpolant by the Illinois method
to an eighth of ``_KINK_GAP``, a few kink-distance evaluations where a fixed 48-halving
bisection ran before) and the landing step, after which the state hops across the kink in
the same iteration on the landing step's last stage. Post-processing traces the vector
field once per kind (impact map, maxima): compile time and memory follow the program's
size. Measured (docs/sensitivity.md): on random 12-in pipes the sensitivities attempt as
many steps per case as :func:`tmjax.simulate` (735; a quarter of them discarded at table
kinks), so their cost in forward solves, 10-13 for 7 parameters, is the cost of one
lane-step; ``df.attrs["steps_per_case"]`` says where a run's attempted steps went.

**Many cases** run as a queue on refilled lanes, the queue engine of :func:`tmjax.simulate`
(:func:`tmjax.solver.ensemble.solve_queue`, docs/solver.md): :func:`case_sensitivities` is
cut into the parts the engine calls (:class:`_CaseTangents` and the tangent stepper's
``init`` and ``step``; after the loop the solution's ``finish`` and :func:`_derivatives`),
so a lane whose trajectory has ended takes the next queued case instead of idling until
the slowest case of its batch ends, and a case's arithmetic does not depend on N or the
cases beside it.

``mode="reverse"`` instead differentiates the discrete solver by ``jax.jacrev`` through
the checkpointed loop: its cost scales with the number of outputs rather than
parameters, but its accuracy is that of the discretisation (about 1e-3 at rtol 1e-10,
no jump terms, no status checks). ``mode="auto"`` picks reverse only when the
parameters outnumber the outputs by more than 4 to 1.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jax.flatten_util import ravel_pytree

from ._compile_cache import compiled_program
from .api import (
    _MIN_WIDTH,
    OUTPUT_COLUMNS,
    _case_outputs,
    _monitors,
    _padded_chunks,
    build_model,
    case_groups,
    default_threads,
    padded_batches,
)
from .cases import NUMERIC_FIELDS, normalise_cases
from .solver.controller import KINK_NOISE, pid_controller
from .solver.ensemble import block_map, serve_width, solve_queue
from .solver.events import BISECTION_STEPS, first_bracket
from .solver.integrate import run_loop
from .solver.maxima import PeakRecords, RunningMaxima, refine_step
from .solver.settings import STATUS_NAMES, MaxKind, SolverSettings, Status
from .solver.status import RUNNING, step_status
from .solver.stepper import LoopState, Stepper
from .sweep import centre_from_placement, placement_from_centre

__all__ = [
    "sensitivity",
    "finite_differences",
    "derivative_flags",
    "DERIVED_PARAMETERS",
    "SENSITIVITY_OUTPUTS",
    "case_sensitivities",
]

#: Parameters that are not case columns but functions of them.
DERIVED_PARAMETERS = {
    "azimuth": "storm-centre azimuth of the release point [deg] (tmjax.sweep convention): "
    "rotating the centre about the release point, d/daz = (-y_tc0 d/dx_tc0 + "
    "x_tc0 d/dy_tc0) pi/180",
    "distance": "distance of the storm centre from the release point [m] at a fixed azimuth: "
    "d/dd = (x_tc0 d/dx_tc0 + y_tc0 d/dy_tc0) / d",
}
_MAXIMA = ("max_speed", "max_horizontal_speed", "max_height", "max_range")
_IMPACT = (
    "range",
    "impact_speed",
    "impact_horizontal_speed",
    "impact_vertical_speed",
    "impact_time",
    "x_impact",
    "y_impact",
)
#: Outputs that :func:`sensitivity` differentiates.
SENSITIVITY_OUTPUTS = _MAXIMA + ("height_at_max_speed",) + _IMPACT
_DEFAULT_OUTPUTS = ("max_speed", "range", "max_height", "impact_speed")
_FLAG_CORNER, _FLAG_TIE, _FLAG_GRAZING = 1, 2, 4
#: RK4 steps in s = sqrt(z) from the end of the adaptive integration to the ground.
_END_GAME_STEPS = 16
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
            comps = {
                "xtc0": -params["ytc0"] * (jnp.pi / 180.0),
                "ytc0": params["xtc0"] * (jnp.pi / 180.0),
            }
            scale = jnp.asarray(1.0)
        elif w == "distance":
            d = jnp.sqrt(params["xtc0"] ** 2 + params["ytc0"] ** 2)
            safe = jnp.where(d > 0.0, d, 1.0)
            # at d = 0 the direction is undefined: take the report's (centre due north)
            comps = {
                "xtc0": jnp.where(d > 0.0, params["xtc0"] / safe, 0.0),
                "ytc0": jnp.where(d > 0.0, params["ytc0"] / safe, 1.0),
            }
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
        tangent,
        primal,
        is_leaf=lambda x: x is None,
    )


def _where_tree(pred, a, b):
    return jax.tree.map(lambda x, y: jnp.where(pred, x, y), a, b)


def _per_k(mask, a, b):
    return jax.tree.map(
        lambda x, y: jnp.where(mask.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b
    )


def _error_norm(weight):
    """Error norm of the controller on the augmented state Y (point 1 of the module doc).

    ``weight`` None: the RMS error of the state (row 0) alone (the tangents ride on the
    state's steps, CVODES' ``errconS = False``); else max(RMS error of the state, weight x
    RMS error of each tangent), weight = rtol / tangent_tolerance.
    """

    def norm(err):
        rms = jnp.sqrt(jnp.mean(err**2, axis=-1))  # (n + 1,)
        if weight is None:
            return rms[0]
        return jnp.maximum(rms[0], weight * jnp.max(rms[1:]))

    return norm


def _gated_bisect(needed, same_side, lo, hi, steps: int = BISECTION_STEPS):
    """:func:`tmjax.solver.events.bisect` where ``needed``: a while loop, so that under
    ``vmap`` the halvings run only in steps where some lane has a bracket (the same
    arithmetic as the fixed-count loop where it runs)."""
    sg = jax.lax.stop_gradient

    def body(c):
        i, a, b = c
        mid = 0.5 * (a + b)
        s = same_side(mid)
        return i + 1, jnp.where(s, mid, a), jnp.where(s, b, mid)

    _, lo, hi = jax.lax.while_loop(
        lambda c: needed & (c[0] < steps), body, (jnp.asarray(0), sg(lo), sg(hi))
    )
    return lo, hi


def _gated_illinois(needed, fn, lo, hi, f_lo, f_hi, width, steps: int = BISECTION_STEPS):
    """Bracket [lo, hi] of the sign change of ``fn`` (values f_lo, f_hi of opposite signs
    at the ends) narrowed by the Illinois method (regula falsi whose retained end has its
    value halved) until it is at most ``width`` wide or ``steps`` evaluations: a while
    loop, so that under ``vmap`` it runs only in steps where some lane needs it. On a
    smooth ``fn`` (a kink distance or the height along a step) it converges
    superlinearly, where a bisection halves the bracket once per evaluation.

    Returns (lo, hi): ``fn`` has the sign of f_lo at lo and of f_hi at hi."""
    sg = jax.lax.stop_gradient

    def body(c):
        i, a, b, fa, fb, last = c
        denom = fb - fa
        m = jnp.where(denom != 0.0, (a * fb - b * fa) / jnp.where(denom != 0.0, denom, 1.0), 0.5)
        # a secant point outside the open bracket (rounding): bisect instead
        m = jnp.where((m > a) & (m < b), m, 0.5 * (a + b))
        fm = fn(m)
        left = (fm > 0.0) == (fa > 0.0)  # the root lies right of m: m replaces a
        # Illinois: an end retained twice in a row has its value halved
        fa_kept = jnp.where(~left & (last == -1), 0.5 * fa, fa)
        fb_kept = jnp.where(left & (last == 1), 0.5 * fb, fb)
        return (
            i + 1,
            jnp.where(left, m, a),
            jnp.where(left, b, m),
            jnp.where(left, fm, fa_kept),
            jnp.where(left, fb_kept, fm),
            jnp.where(left, 1, -1),
        )

    init = (jnp.asarray(0), sg(lo), sg(hi), sg(f_lo), sg(f_hi), jnp.asarray(0))
    _, lo, hi, _, _, _ = jax.lax.while_loop(
        lambda c: needed & (c[0] < steps) & (c[2] - c[1] > width), body, init
    )
    return lo, hi


def _maybe(pred, fn, x):
    """fn(x) where ``pred``, else x: a loop of at most one iteration, so that under ``vmap``
    fn runs only in steps where some lane needs it (a ``lax.cond`` would run it always)."""

    def body(c):
        return jnp.asarray(False), fn(c[1])

    return jax.lax.while_loop(lambda c: c[0], body, (pred, x))[1]


#: [s] a step across a table kink is retried to end this long before it, and the state then
#: hops across it (module docstring, "Cost")
_KINK_GAP = 1e-8

#: [s] the ground root of a step is bracketed to this width (the state there is mapped to
#: z = 0 by the impact map, exact to first order in the remaining height)
_ROOT_WIDTH = 1e-10

#: a step that ends above the ground with an estimated time to impact below this many
#: ``impact_time_tolerance`` is the last adaptive step
_NEAR = 1.5


class _TangentLoopState(LoopState):
    """The loop state of :class:`_TangentStepper`: :class:`LoopState` and the end time of
    a pending kink landing (the retried step that ends ``_KINK_GAP`` before a kink; +inf
    when none), after which the state hops across the kink in the same iteration."""

    kink_land: jnp.ndarray | None = None
    #: attempted steps discarded because they straddle a table kink (retried to land
    #: before it, or replaced by a hop from their start): the kink handling's own cost
    kink_retries: jnp.ndarray | None = None
    #: attempted steps discarded because they reach the ground (retried to end
    #: ``impact_time_tolerance`` before the impact)
    ground_retries: jnp.ndarray | None = None


def _primal(x):
    """The primal row of an augmented state (..., n + 1, d) -> (..., d)."""
    return x[..., 0, :]


class _TangentStepper(Stepper):
    """The events mode of :class:`~tmjax.solver.stepper.Stepper` for the augmented state
    of the forward sensitivities: one array Y (n + 1, d), row 0 the primal state y
    flattened, rows 1..n the tangents (module docstring, "Cost").

    Every step is sampled, searched (ground, switch surfaces) and refined (maxima) on the
    interpolant of the primal row alone; the full interpolant of Y is evaluated only
    where a state is kept: the step's cut (switch or ground), the maxima. The bisections
    and the state reset at a switch run only in steps that need them (:func:`_gated_bisect`,
    :func:`_maybe`). ``height``, ``monitors``, ``companions``, ``switches`` and
    ``primal_field``, ``primal_kinks`` act on the flat primal y; ``vector_field``,
    ``on_switch``, ``kinks``, ``jumps`` and ``norm`` on Y.

    A table kink: a step across one (its kink distances change sign) is retried to end
    ``_KINK_GAP`` before the first crossing (located on the primal interpolant by
    :func:`_gated_illinois`); when that landing step is accepted the state hops across
    the kink in the same iteration (an Euler step of 2 ``_KINK_GAP`` on the step's last
    stage, the vector field at its end) and the solver restarts, so that no step has
    stages on both sides of a kink. (A step that starts within 3 ``_KINK_GAP`` of a kink
    ahead hops too, on a vector field of its own.)

    The ground: a step that reaches it is retried to end ``impact_time_tolerance`` before
    the impact (the root on the interpolant), so that no step integrates the tangents
    into the ground, where the inflow ~ sqrt(z) makes df/dy ~ 1/sqrt(z); the caller
    integrates the last stretch in s = sqrt(z). A step that ends with an estimated time
    to impact below 1.5 ``impact_time_tolerance`` ends the flight.
    """

    primal_field: Callable | None = None
    primal_kinks: Callable | None = None  # (t, y) -> kink distances, for the kink hop
    time_to_ground: object = None  # impact_time_tolerance (may be traced) [s]

    def init(self, y0, t_max) -> _TangentLoopState:
        solver, term, controller = self.solver, self.term, self.controller
        t0 = jnp.asarray(0.0)
        t_max = jnp.asarray(t_max, dtype=t0.dtype)
        y = _primal(y0)
        # the initial step from the primal alone (Hairer's estimate, as for simulate): the
        # augmented field is not traced for it
        primal_term = diffrax.ODETerm(lambda tt, yy, args: self.primal_field(tt, yy))
        tnext, _ = pid_controller(self.settings).init(
            primal_term, t0, t_max, y, None, None, solver.func, solver.error_order(term)
        )
        tnext, ctrl_state = controller.init(
            term,
            t0,
            t_max,
            y0,
            jnp.minimum(tnext, t_max) - t0,
            None,
            solver.func,
            solver.error_order(term),
        )
        tnext = jnp.minimum(tnext, t_max)
        solver_state = solver.init(term, t0, tnext, y0, None)
        m0, c0 = self.monitors(t0, y), self.companions(t0, y)
        _, m0_rate = jax.jvp(self.monitors, (t0, y), (jnp.ones_like(t0), self.primal_field(t0, y)))
        return _TangentLoopState(
            t=t0,
            y=y0,
            t1=tnext,
            t_max=t_max,
            solver_state=solver_state,
            controller_state=ctrl_state,
            made_jump=jnp.asarray(False),
            status=jnp.asarray(RUNNING),
            steps=jnp.asarray(0),
            accepted=jnp.asarray(0),
            maxima=RunningMaxima.start(t0, m0, c0),
            peaks=PeakRecords.start(t0, y0, m0, m0_rate),
            # carried, not recomputed (Stepper.init: a recomputed sign after a restart may
            # disagree with the bisection's)
            side=self.switches(t0, y) > 0.0,
            kink_land=jnp.asarray(jnp.inf, dtype=t0.dtype),
            kink_retries=jnp.asarray(0),
            ground_retries=jnp.asarray(0),
        )

    def step(self, s: _TangentLoopState) -> _TangentLoopState:
        solver, settings = self.solver, self.settings
        (
            y1,
            dense,
            solver_state1,
            solver_result,
            finite,
            keep,
            t_new,
            tnext,
            made_jump,
            ctrl_state,
            ctrl_result,
        ) = self.attempt(s)
        full = solver.interpolation_cls(t0=s.t, t1=s.t1, **dense)
        primal = solver.interpolation_cls(
            t0=s.t, t1=s.t1, **{k: _primal(v) for k, v in dense.items()}
        )
        t, t1 = s.t, s.t1
        h = t1 - t
        y_start = _primal(s.y)
        ts = t + self._fractions() * h
        ys = jnp.where(
            finite,
            jax.vmap(primal.evaluate)(ts),
            jnp.broadcast_to(y_start, ts.shape + y_start.shape),
        )
        # the ground: a sample at or below it, or a step end just above it
        z = jax.vmap(self.height)(ys)
        below = z <= 0.0
        ground = keep & jnp.any(below)
        tol = self.time_to_ground
        z_rate = (z[-1] - z[-2]) * settings.samples / h
        near = keep & ~ground & (z_rate < 0.0) & (z[-1] > 0.0) & (z[-1] <= -_NEAR * tol * z_rate)
        # the root by the Illinois method on the primal interpolant (from the first sample
        # at or below the ground and the one before it, or the step's start)
        g_lo, g_hi, first = first_bracket(t, ts, below)
        z_lo = jnp.where(first == 0, self.height(y_start), z[jnp.maximum(first - 1, 0)])
        lo, hi = _gated_illinois(
            ground,
            lambda tt: self.height(primal.evaluate(tt)),
            g_lo,
            g_hi,
            z_lo,
            z[first],
            _ROOT_WIDTH,
        )
        t_root = jax.lax.stop_gradient(0.5 * (lo + hi))
        # the first crossing of a switch surface (events.locate_crossing, gated)
        crossed_at = (jax.vmap(self.switches)(ts, ys) > 0.0) != s.side[None, :]
        any_j = jnp.any(crossed_at, axis=0)
        j = jnp.argmin(jnp.where(any_j, ts[jnp.argmax(crossed_at, axis=0)], jnp.inf))
        crossed = keep & jnp.any(any_j)
        c_lo, c_hi, _ = first_bracket(t, ts, crossed_at[:, j])
        side_j = s.side[j]
        _, t_cross = _gated_bisect(
            crossed,
            lambda tt: (self.switches(tt, primal.evaluate(tt))[j] > 0.0) == side_j,
            c_lo,
            c_hi,
        )
        t_cross = jax.lax.stop_gradient(t_cross)
        cross = crossed & ~(ground & (t_root <= t_cross))
        ground = ground & ~cross
        near = near & ~cross
        t_land = t_root - tol
        retry = ground & (t_land > t + 0.25 * tol)
        hop = jnp.asarray(False)
        landed = jnp.asarray(False)
        kink_retry = jnp.asarray(False)
        ground_retry = retry
        kink_land = s.kink_land
        kink_state = isinstance(s.controller_state, tuple) and len(s.controller_state) == 4
        hopping = self.primal_kinks is not None and kink_state
        if hopping:
            # A step across a kink of the vector field (a table node: df/dy jumps) carries an
            # O(h) error of the tangents whatever the kink's place in the step (Tsit5's
            # weights at c = 1 are large): the step is retried to end _KINK_GAP before the
            # kink, and once that landing step is accepted the state hops across the kink
            # (below) and the solver restarts on the far side.
            g_start, j_start = s.controller_state[1], s.controller_state[2]
            g_end = jax.lax.stop_gradient(self.primal_kinks(t1, _primal(y1)))
            moving = jnp.abs(g_end - g_start) > KINK_NOISE
            if j_start is not None:
                j_end = jax.lax.stop_gradient(self.jumps(t1, y1))
                moving = moving & jnp.all((j_start != 0.0) & ((j_start > 0.0) == (j_end > 0.0)))
            across = finite & moving & ((g_start > 0.0) != (g_end > 0.0))
            estimate = jnp.where(across, g_start / jnp.where(across, g_start - g_end, 1.0), jnp.inf)
            jk = jnp.argmin(estimate)
            straddle = jnp.any(across)
            _, k_hi = _gated_illinois(
                straddle,
                lambda tt: self.primal_kinks(tt, primal.evaluate(tt))[jk],
                t,
                t1,
                g_start[jk],
                g_end[jk],
                0.125 * _KINK_GAP,
            )
            t_kink = jax.lax.stop_gradient(k_hi)
            t_cut = jnp.where(cross, t_cross, jnp.where(ground, t_root, t1))
            straddle = straddle & (t_kink <= t_cut)
            hop = straddle & (t_kink - t <= 3.0 * _KINK_GAP)
            kink_retry = straddle & ~hop
            t_land = jnp.where(kink_retry, t_kink - _KINK_GAP, t_land)
            ground_retry = retry & ~straddle
            retry = ground_retry | kink_retry
            cross, ground, near = cross & ~straddle, ground & ~straddle, near & ~straddle
            # the landing step (ends where a retry put it, crosses nothing) hops on
            landed = keep & ~retry & ~hop & ~cross & ~ground & ~near & (t1 == s.kink_land)
            kink_land = jnp.where(
                kink_retry, t_land, jnp.where(t1 >= s.kink_land, jnp.inf, kink_land)
            )
        at_root = ground & ~retry
        hit = at_root | near
        accept = keep & ~retry & ~hop
        t_end = jnp.where(cross, t_cross, jnp.where(at_root, t_root, t1))
        y_end = jnp.where(cross | at_root, full.evaluate(t_end), y1)
        peaks = refine_step(
            self.monitors,
            self.companions,
            primal,
            t,
            y_start,
            h,
            ts,
            ys,
            t_end,
            _primal(y_end),
            settings.samples,
        )
        # a best sample at the step's end time is the end point (the interpolant there
        # equals the end state to rounding, which may put the sample a rounding error
        # above it): a monitor still rising at the impact has its maximum at the impact
        at_end = peaks.end_better | (peaks.time >= t_end)
        peaks = eqx.tree_at(
            lambda p: (p.end_better, p.kind),
            peaks,
            (at_end, jnp.where(at_end, MaxKind.END, peaks.kind)),
        )
        k = peaks.time.shape[0]
        states = _per_k(
            peaks.end_better,
            jnp.broadcast_to(y_end, (k,) + y_end.shape),
            jax.vmap(full.evaluate)(peaks.time),
        )
        peaks = eqx.tree_at(lambda p: p.state, peaks, states)
        maxima, improve = s.maxima.update(accept, peaks.value, peaks.time, peaks.companions)
        records = s.peaks.update(peaks, improve, accept, hit, h)
        y_end = _maybe(cross, lambda yy: self.on_switch(t_cross, yy, j, side_j), y_end)
        t_next = jnp.where(accept, t_end, t)
        y_next = jnp.where(accept, y_end, s.y)
        if hopping:
            # across the kink: from the landing step's end on its last stage (FSAL: the
            # vector field at y1), or from a start within 3 _KINK_GAP of the kink on the
            # attempt's first stage (the vector field at (t, y): Runge-Kutta's k_1 = h f,
            # diffrax's dense output; a second copy of the augmented vector field in the
            # loop body cost compile time and program size, measured in
            # docs/sensitivity.md)
            t_hop = jnp.where(landed, t1 + 2.0 * _KINK_GAP, t_kink + _KINK_GAP)
            f_end = self._end_rate(t1, y1, solver_state1)
            f_start = dense["k"][0] / jnp.where(h == 0.0, 1.0, h)
            y_hop = jnp.where(
                landed,
                y1 + (t_hop - t1) * f_end,
                jnp.where(hop, s.y + (t_hop - t) * f_start, s.y),
            )
            jumped = hop | landed
            t_next = jnp.where(jumped, t_hop, t_next)
            y_next = jnp.where(jumped, y_hop, y_next)
        side = jnp.where(cross & (jnp.arange(s.side.shape[0]) == j), ~s.side, s.side)
        tnext = jnp.where(cross, jnp.minimum(t_cross + (tnext - t_new), s.t_max), tnext)
        tnext = jnp.where(retry, t_land, tnext)
        made_jump = jnp.where(retry, s.made_jump, made_jump | cross)  # restart after a switch
        ctrl_state = jax.tree.map(
            lambda a, b: jnp.where(retry, a, b), s.controller_state, ctrl_state
        )
        if hopping:
            # past the kink, restarted there: after a landing the controller's proposal
            # (shifted by the hop), after a hop from the start a step as long as the one
            # attempted; the controller's kink distances are those of the hopped state
            tnext = jnp.where(landed, jnp.minimum(t_hop + (tnext - t1), s.t_max), tnext)
            tnext = jnp.where(hop, jnp.minimum(t_hop + h, s.t_max), tnext)
            made_jump = made_jump | jumped
            g_hop = jax.lax.stop_gradient(self.primal_kinks(t_hop, _primal(y_hop)))
            # (a hop from the start discards the attempt: the state before it, else the
            # landing step's)
            before = jax.tree.map(lambda a, b: jnp.where(hop, a, b), s.controller_state, ctrl_state)
            pid_state, _, j_state, t_stop = before
            ctrl_state = jax.tree.map(
                lambda a, b: jnp.where(jumped, a, b),
                (pid_state, g_hop, j_state, t_stop),
                ctrl_state,
            )
        steps = s.steps + 1
        status = step_status(
            hit=hit,
            reached_t_max=accept & ~cross & (t1 >= s.t_max),
            solver_failed=(solver_result != diffrax.RESULTS.successful)
            | (ctrl_result != diffrax.RESULTS.successful),
            rejected_nonfinite=~keep & ~finite,
            dt=tnext - t_next,
            settings=settings,
            steps=steps,
        )
        return eqx.tree_at(
            lambda q: (
                q.t,
                q.y,
                q.t1,
                q.solver_state,
                q.controller_state,
                q.made_jump,
                q.status,
                q.steps,
                q.accepted,
                q.maxima,
                q.peaks,
                q.side,
                q.kink_land,
                q.kink_retries,
                q.ground_retries,
            ),
            s,
            (
                t_next,
                y_next,
                tnext,
                jax.tree.map(lambda a, b: jnp.where(accept, a, b), solver_state1, s.solver_state),
                ctrl_state,
                made_jump,
                status,
                steps,
                s.accepted + accept.astype(steps.dtype),
                maxima,
                records,
                side,
                kink_land,
                s.kink_retries + (kink_retry | hop).astype(steps.dtype),
                s.ground_retries + ground_retry.astype(steps.dtype),
            ),
        )


def _batched_jvp(fn, primals, tangents):
    """fn(*primals) and its JVPs along a leading axis of ``tangents`` (one linearisation,
    the directions batched: the primal computation is not repeated per direction)."""
    return jax.vmap(lambda *d: eqx.filter_jvp(fn, primals, d), out_axes=(None, 0))(*tangents)


class _CaseTangents(eqx.Module):
    """One case's model, its initial state and their tangents along the n parameter
    directions (the S_i(0) = s_i dy0/dp_i of the module docstring and the model's
    d/dp_i), with the Jacobian-vector products every part below uses.

    Built from the case's parameters by :meth:`build` (traceable); the queue engine
    rebuilds it in each part (``init``, ``step``, ``finish``) from the lane's parameters,
    as :func:`tmjax.simulate` rebuilds its model.
    """

    model: eqx.Module
    dmodel: object  # the model's tangents, leading axis n (None where constant)
    y0: object
    dy0: object
    scales: jnp.ndarray  # (n,) s_i
    n: int = eqx.field(static=True)

    @classmethod
    def build(cls, params: dict, group: dict, wrt: tuple) -> _CaseTangents:
        n = len(wrt)
        directions, scales = _directions(params, wrt)
        base = {f: params[f] for f in directions}

        def build(sub):
            return build_model({**params, **sub}, group)

        model, y0 = build(base)
        dmodel, dy0 = jax.vmap(lambda e: eqx.filter_jvp(build, (base,), (e,))[1])(directions)
        return cls(
            model=model, dmodel=dmodel, y0=y0, dy0=_zeros_for_none(dy0, y0, n), scales=scales, n=n
        )

    def field(self, t, y, m):
        return m.vector_field(t, y)

    # -- the augmented state as one array Y (n + 1, d): row 0 the flattened primal state,
    # rows 1..n the tangents (so that every stage sum, error norm and selection of the loop
    # is one operation, not one per state leaf and tangent)
    def unravel(self, flat):
        """The model's state pytree from a flat primal row."""
        return ravel_pytree(self.y0)[1](flat)

    def flatten(self, y, dy):
        """Y (n + 1, d) from the state pytree y and its tangents dy (leading axis n)."""
        rows = jax.vmap(lambda d: ravel_pytree(d)[0])(dy)
        return jnp.concatenate([ravel_pytree(y)[0][None], rows])

    def split(self, Y):
        """(y, dy) pytrees from Y (n + 1, d)."""
        return self.unravel(Y[0]), jax.vmap(self.unravel)(Y[1:])

    @property
    def Y0(self):
        return self.flatten(self.y0, self.dy0)

    def on_flat(self, fn):
        """fn(t, y) of the state pytree as a function of the flat primal row."""
        return lambda t, flat: fn(t, self.unravel(flat))

    def tangent_map(self, fn, y, dy):
        """fn(y, model) and its JVPs with tangents (dy_i, dmodel_i), i = 1 .. n."""
        out, d = _batched_jvp(fn, (y, self.model), (dy, self.dmodel))
        return out, _zeros_for_none(d, out, self.n)

    def augmented_field(self, t, Y, args):
        """(f, (df/dy) S_i + df/dp_i): the forward sensitivity equations (module docstring),
        on the augmented array Y."""
        y, dy = self.split(Y)
        return self.flatten(*self.tangent_map(lambda yy, mm: self.field(t, yy, mm), y, dy))

    def primal_field(self, t, flat):
        return ravel_pytree(self.field(t, self.unravel(flat), self.model))[0]

    def flat_saltation(self, t, Y, j, side_before):
        return self.flatten(*self.saltation(t, self.split(Y), j, side_before))

    def saltation(self, t, state, j, side_before):
        """Jump of the tangents on a discontinuity surface g_j = 0 (point 2 of the module
        docstring): S+ = S- + (f+ - f-) (dg/dp_i) / (dg/dt)."""
        model = self.model
        y, dy = state
        ref = model.reference_point(y)
        # the surface's normal and the field's length scale (WindField.discontinuity_normal;
        # the report's field: radial from the moving centre, r1)
        radial, length = model.tornado.discontinuity_normal(t, ref.position, j)
        # evaluate f on each side of the surface: nudge the translated point along the normal
        delta = 1e-7 * length * jnp.where(side_before, 1.0, -1.0)

        def nudged(sign):
            return eqx.tree_at(lambda q: q.position, y, y.position + sign * delta * radial)

        f_sides = jax.vmap(lambda sign: self.field(t, nudged(sign), model))(jnp.array([1.0, -1.0]))
        f_before, f_after = (
            jax.tree.map(lambda x: x[0], f_sides),
            jax.tree.map(lambda x: x[1], f_sides),
        )

        def g(tt, yy, mm):
            return mm.discontinuities(tt, yy)[j]

        _, g_rate = jax.jvp(lambda tt, yy: g(tt, yy, model), (t, y), (jnp.ones_like(t), f_before))
        _, dg = self.tangent_map(lambda yy, mm: g(t, yy, mm), y, dy)  # (n,)
        factor = dg / jnp.where(g_rate == 0.0, 1.0, g_rate)
        jump = jax.tree.map(lambda a, b: a - b, f_after, f_before)
        return (
            y,
            jax.tree.map(
                lambda s_, d: s_ + factor.reshape((-1,) + (1,) * d.ndim) * d[None], dy, jump
            ),
        )


def _tangent_stepper(
    case: _CaseTangents,
    settings: SolverSettings,
    impact_time_tolerance: float = 1e-5,
    tangent_tolerance: float | None = 1e-7,
    kink_hops: bool = True,
) -> _TangentStepper:
    """The stepper of the state (y, dy) of one case (module docstring, points 1 and 2)."""
    model = case.model
    monitors, companions, height = _monitors(model)
    kinks, jumps = case.on_flat(model.kinks), case.on_flat(model.discontinuities)
    return _TangentStepper(
        vector_field=case.augmented_field,
        height=lambda y: height(case.unravel(y)),
        monitors=case.on_flat(monitors),
        companions=case.on_flat(companions),
        settings=settings,
        # kinks of the vector field: steps land on them (KinkLandingController), no restart
        kinks=lambda t, Y: kinks(t, Y[0]),
        jumps=lambda t, Y: jumps(t, Y[0]),
        # the wind's jumps: the integration stops there and the tangents jump
        switches=jumps,
        on_switch=case.flat_saltation,
        norm=_error_norm(
            None
            if tangent_tolerance is None
            else settings.rtol / jnp.maximum(tangent_tolerance, settings.rtol)
        ),
        record_states=True,
        time_to_ground=jnp.asarray(impact_time_tolerance),
        primal_field=case.primal_field,
        primal_kinks=kinks if kink_hops else None,
    )


def _height_of(y, m):
    return m.reference_point(y).position[2]


def _impact_map(case: _CaseTangents, y, m, t_final):
    """State and time at z = 0 from a state just above it (point 3 of the module docstring).

    The last stretch is integrated with the height's square root s = sqrt(z) as the
    independent variable (dy/ds = 2 s f / (dz/dt), dt/ds = 2 s / (dz/dt)): the inflow
    ~ sqrt(z) makes df/dy ~ 1/sqrt(z) there, which a linear extrapolation in t would
    integrate to half its value (a 1e-4 error of the impact velocity's derivatives,
    measured), while in s the right-hand side is smooth and classical RK4 is exact to
    far below the tolerance. Its derivative carries dt*/dp = -(dz/dp)/(dz/dt).
    """

    def rhs(ss, tt, q):  # d(t, y)/ds
        f = case.field(tt, q, m)
        _, z_rate = jax.jvp(lambda qq: _height_of(qq, m), (q,), (f,))
        k = 2.0 * ss / jnp.where(z_rate < 0.0, z_rate, -1.0)
        return k, jax.tree.map(lambda a: a * k, f)

    # classical RK4 as a loop over steps and stages (the vector field traced once)
    c_stage = jnp.array([0.0, 0.5, 0.5, 1.0])
    w_stage = jnp.array([1.0, 2.0, 2.0, 1.0]) / 6.0

    def step(carry, _):
        s, t, yy, ds = carry

        def stage(acc, cw):
            kt, ky, sum_t, sum_y = acc
            c, w = cw
            kt, ky = rhs(
                s + c * ds, t + c * ds * kt, jax.tree.map(lambda a, b: a + c * ds * b, yy, ky)
            )
            return (kt, ky, sum_t + w * kt, jax.tree.map(lambda a, b: a + w * b, sum_y, ky)), None

        zero_y = jax.tree.map(jnp.zeros_like, yy)
        (_, _, sum_t, sum_y), _ = jax.lax.scan(
            stage, (jnp.zeros_like(t), zero_y, jnp.zeros_like(t), zero_y), (c_stage, w_stage)
        )
        return (s + ds, t + ds * sum_t, jax.tree.map(lambda a, b: a + ds * b, yy, sum_y), ds), None

    z = _height_of(y, m)
    above = z > 0.0
    s0 = jnp.sqrt(jnp.where(above, z, 1.0))
    ds = -s0 / _END_GAME_STEPS
    (_, t_hit, y_hit, _), _ = jax.lax.scan(step, (s0, t_final, y, ds), None, length=_END_GAME_STEPS)
    # a state on (or by rounding just below) the ground, as left by a located root: the
    # Newton step y -> y + f tau, tau = -z / (dz/dt), exact to first order there
    f = case.field(t_final, y, m)
    _, z_rate = jax.jvp(lambda q: _height_of(q, m), (y,), (f,))
    tau = -z / jnp.where(z_rate == 0.0, -1.0, z_rate)
    y_newton = jax.tree.map(lambda a, b: a + b * tau, y, f)
    return _where_tree(above, y_hit, y_newton), jnp.where(above, t_hit, t_final + tau)


def _model_monitors(t, y, m):
    return _monitors(m)[0](t, y)


def _impact_derivatives(case: _CaseTangents, sol):
    """The impact outputs (:data:`_IMPACT`) followed by the monitors at the impact, and
    their derivatives through the impact map: (len(_IMPACT) + 4,), (n, len(_IMPACT) + 4)."""

    def impact_outputs(y, m):
        ys, ts = _impact_map(case, y, m, sol.t_final)
        ref = m.reference_point(ys)
        v, x = ref.velocity, ref.position
        return jnp.concatenate(
            [
                jnp.stack(
                    [
                        jnp.sqrt(x[0] ** 2 + x[1] ** 2 + 1e-300),
                        jnp.sqrt(jnp.sum(v * v)),
                        jnp.sqrt(v[0] ** 2 + v[1] ** 2 + 1e-300),
                        v[2],
                        ts,
                        x[0],
                        x[1],
                    ]
                ),
                _model_monitors(ts, ys, m),
            ]
        )

    y_f, dy_f = case.split(sol.y_final)
    return case.tangent_map(impact_outputs, y_f, dy_f)


def _at_maxima(case: _CaseTangents, sol):
    """The monitors and their time rates at every recorded maximum, with their JVPs along
    the n parameter directions and along the flow (n + 1 directions, one linearisation):
    (k, 2k) values and (k, n + 1, 2k) derivatives for the k monitors."""
    model, n = case.model, case.n

    def monitors_and_rates(t, y, m):
        """The monitors and their time rates along the flow (one vector field)."""
        f = case.field(t, y, m)
        mon, rate = jax.jvp(
            lambda tt, yy: _model_monitors(tt, yy, m), (t, y), (jnp.ones_like(t), f)
        )
        return jnp.concatenate([mon, rate])

    def at_maximum(t_k, y_k, dy_k):
        f_k = case.field(t_k, y_k, model)
        d_t = jnp.concatenate([jnp.zeros(n, dtype=t_k.dtype), jnp.ones(1, dtype=t_k.dtype)])
        d_y = jax.tree.map(lambda d, f: jnp.concatenate([d, f[None]]), dy_k, f_k)
        d_m = jax.tree.map(lambda d: jnp.concatenate([d, jnp.zeros_like(d[:1])]), case.dmodel)
        return _batched_jvp(monitors_and_rates, (t_k, y_k, model), (d_t, d_y, d_m))

    y_max, dy_max = jax.vmap(case.split)(sol.state_at_max)
    return jax.vmap(at_maximum)(sol.argmax_time, y_max, dy_max)


def _maxima_derivatives(sol, n, at_max_values, at_max_derivs, impact_values, impact_derivs):
    """Values and derivatives of the maxima (:data:`_MAXIMA`) and of the height at the
    maximum speed (point 3 of the module docstring: the envelope theorem at an interior
    maximum, the impact map at one at the impact)."""
    n_imp, k_mon = len(_IMPACT), len(_MAXIMA)
    values, derivs = {}, {}
    for idx, name in enumerate(_MAXIMA):
        kind = sol.max_kind[idx]
        d = at_max_derivs[idx]
        d_interior = d[:n, idx]
        # The vertex t_k is the interpolant's (parabolic refinement), off the true maximiser
        # t* by dt = -rate / rate_rate; the envelope derivative at t* is d_interior + (d
        # rate / dp) (t* - t_k) to first order (measured: 3e-3 relative on a near-ground
        # maximum of a 3-DOF case without it).
        rate, d_rate, rate_rate = (
            at_max_values[idx, k_mon + idx],
            d[:n, k_mon + idx],
            d[n, k_mon + idx],
        )
        shift = -rate / jnp.where(rate_rate < 0.0, rate_rate, -jnp.inf)
        d_interior = jnp.where(kind == MaxKind.VERTEX, d_interior + d_rate * shift, d_interior)
        at_end = kind == MaxKind.END
        values[name] = jnp.where(at_end, impact_values[n_imp + idx], sol.maxima[idx])
        derivs[name] = jnp.where(at_end, impact_derivs[:, n_imp + idx], d_interior)

    # height at the maximum speed: its time moves with the parameters,
    # dt_m/dp = -(d rate/dp) / (d rate/dt)
    d0 = at_max_derivs[0]
    speed_rate_rate = d0[n, k_mon]
    dt_max = -d0[:n, k_mon] / jnp.where(speed_rate_rate == 0.0, -1.0, speed_rate_rate)
    d_z, z_rate = d0[:n, 2], at_max_values[0, k_mon + 2]
    kind_s = sol.max_kind[0]
    values["height_at_max_speed"] = jnp.where(
        kind_s == MaxKind.END, impact_values[n_imp + 2], sol.at_max[0, 0]
    )
    derivs["height_at_max_speed"] = jnp.where(
        kind_s == MaxKind.END, 0.0, jnp.where(kind_s == MaxKind.START, d_z, d_z + z_rate * dt_max)
    )
    return values, derivs


def _derivatives(case: _CaseTangents, sol):
    """(values, derivs, diagnostics, status, steps) of one case from its solution (the
    returns of :func:`case_sensitivities`)."""
    impact_values, impact_derivs = _impact_derivatives(case, sol)  # (11,), (n, 11)
    at_max_values, at_max_derivs = _at_maxima(case, sol)  # (k, 2k), (k, n+1, 2k)
    values, derivs = _maxima_derivatives(
        sol, case.n, at_max_values, at_max_derivs, impact_values, impact_derivs
    )
    for idx, name in enumerate(_IMPACT):
        values[name] = impact_values[idx]
        derivs[name] = impact_derivs[:, idx]
    derivs = {k: v / case.scales for k, v in derivs.items()}
    diagnostics = dict(
        max_kind=sol.max_kind,
        gap=(sol.maxima - sol.second_peak) / jnp.maximum(jnp.abs(sol.maxima), 1e-300),
        impact_sine=jnp.abs(impact_values[3]) / jnp.maximum(impact_values[1], 1e-300),
    )
    return values, derivs, diagnostics, sol.status, sol.accepted


def _case_parts(params: dict, group: dict, settings: SolverSettings, wrt: tuple, **options):
    """One case's pieces for the loop: (_CaseTangents, _TangentStepper)."""
    case = _CaseTangents.build(params, group, wrt)
    return case, _tangent_stepper(case, settings, **options)


def case_sensitivities(
    params: dict,
    group: dict,
    settings: SolverSettings,
    wrt: tuple,
    impact_time_tolerance: float = 1e-5,
    tangent_tolerance: float | None = 1e-7,
    kink_hops: bool = True,
):
    """Outputs and their derivatives for one case (traceable; :func:`sensitivity` runs the
    same parts on refilled lanes, :func:`_forward_queue_program`).

    Returns (values, derivs, diagnostics, status, steps): dicts over
    :data:`SENSITIVITY_OUTPUTS` of scalars and of (len(wrt),) derivatives in SI per unit
    of each parameter; the inputs of :func:`derivative_flags` (kinds of the maxima, their
    relative gap to the next separate peak, the sine of the impact angle); the trajectory
    status and its accepted steps.
    """
    case, stepper = _case_parts(
        params,
        group,
        settings,
        wrt,
        impact_time_tolerance=impact_time_tolerance,
        tangent_tolerance=tangent_tolerance,
        kink_hops=kink_hops,
    )
    state = run_loop(lambda st: stepper.step(st), stepper.init(case.Y0, params["t_max"]), settings)
    return _derivatives(case, stepper.finish(state))


def derivative_flags(
    diagnostics, tie_tolerance: float = 1e-4, grazing_angle_deg: float = 1.0
) -> dict:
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
        flags[name] = (
            np.where(kind[..., idx] == MaxKind.SAMPLE, _FLAG_CORNER, 0)
            | np.where(gap[..., idx] < tie_tolerance, _FLAG_TIE, 0)
            | np.where(at_impact, _FLAG_GRAZING, 0)
        )
    flags["height_at_max_speed"] = flags["max_speed"] & (_FLAG_CORNER | _FLAG_TIE)
    for name in _IMPACT:
        flags[name] = np.where(grazing, _FLAG_GRAZING, 0)
    return flags


#: vectorised lanes of the forward program (``sensitivity(lanes=...)``): the width of the
#: chunks before the queue engine, so that one case costs what it did (it runs alone on a
#: queue whose other lanes idle) and its arithmetic is that of the chunked program.
#: Measured on 256 random pipes (docs/sensitivity.md, "Levers measured"): 16 and 32 lanes
#: were at best ~20 % cheaper per case, within the shared machine's noise at load 4-6,
#: while one case alone costs ~3x the wall time on 32 lanes; kept at 8 (to revisit on a
#: quiet machine).
SENSITIVITY_LANES = 8
#: queued cases per lane per program call (as tmjax.api.QUEUE_PER_LANE for simulate; at
#: 16 per lane the queue's tail leaves ~10 % of the lane steps idle)
_QUEUE_PER_LANE = 16
#: a group is split over the threads only when every part keeps this many lane widths
#: of cases (shorter queues spend more of their time in the tail, but both cores work)
_SPLIT_WIDTHS = 4


def _forward_queue_program(group_items, settings, wrt, options, width):
    """(params (Q,), n_valid) -> ((values, derivs, diagnostics, status, accepted steps),
    attempted steps, loop iterations) of a queue of cases of one group on ``width``
    refilled lanes: the parts of :func:`case_sensitivities` (``init``, the tangent
    stepper's ``step``, ``finish`` and the derivatives) run by
    :func:`tmjax.solver.ensemble.solve_queue` as :func:`tmjax.simulate`'s queue runs
    its stepper (docs/solver.md, "The queue engine"). Every part runs at a fixed width
    (the step at ``width`` lanes, the initialisation and the finishing at
    ``serve_width(width)``), so a case's arithmetic does not depend on its lane, the cases
    beside it or N (tested)."""
    group, options = dict(group_items), dict(options)

    def init(p):
        case, stepper = _case_parts(p, group, settings, wrt, **options)
        return stepper.init(case.Y0, p["t_max"])

    def step(p, state):
        return _case_parts(p, group, settings, wrt, **options)[1].step(state)

    def finish(p, state):
        case, stepper = _case_parts(p, group, settings, wrt, **options)
        sol = stepper.finish(state)
        return _derivatives(case, sol), (sol.steps, state.kink_retries, state.ground_retries)

    def run(params, n_valid):
        records, iterations = solve_queue(init, step, params, n_valid, width=width)
        out, attempted = block_map(
            lambda a: finish(*a), (params, records), serve_width(width), n_valid
        )
        return out, attempted, iterations

    return run


#: compiled sensitivity programs by (kind, group, settings, ...) and argument shapes
_PROGRAMS: dict = {}

#: absl's "FATAL" level: only fatal C++ messages pass while a sensitivity program compiles
_ABSL_FATAL = 3


@contextlib.contextmanager
def _slow_compile_alarm_silenced():
    """XLA's C++ log held at FATAL while a sensitivity program compiles.

    XLA prints "Very slow compile? If you want to file a bug ..." (its slow-operation
    alarm, an ERROR-level message of xla/service/slow_operation_alarm.cc) when a compile
    runs past its threshold: issue 12 reports it twice on a 294 s cold compile of this
    program (on the 2-core machine with JAX 0.10.2 it did not print in a 117-129 s cold
    compile, before or after this change). The compile is known to be long, it is not a
    bug to file, and :func:`_program` prints what is happening instead. Decision:
    silence C++ messages below FATAL only for the compile (a compile error still raises
    in Python), then restore the level the user chose with ``TF_CPP_MIN_LOG_LEVEL``
    (absl's default, 0, where unset). Without JAX's setter (a jaxlib that lacks it)
    nothing is changed.
    """
    try:
        from jax._src.lib import utils as jax_lib_utils

        set_level = jax_lib_utils.absl_set_min_log_level
    except (ImportError, AttributeError):
        set_level = None
    if set_level is not None:
        set_level(_ABSL_FATAL)
    try:
        yield
    finally:
        if set_level is not None:
            try:
                level = int(os.environ.get("TF_CPP_MIN_LOG_LEVEL", "0"))
            except ValueError:
                level = 0
            set_level(level)


def _program(program, args, progress):
    """The compiled program for ``program`` and the arguments' shapes, compiled ahead of
    time once per session with a message (cold, the 6-DOF forward program takes about a
    minute on the 2-core machine; warm, it is read back from the stored program).

    ``program``: ("forward", group, settings, wrt, options, lanes) or ("reverse", group,
    settings, outputs, wrt); ``args``: the forward queue's (params, n_valid), the reverse
    chunk's (params,).
    """
    specs = jax.tree.map(lambda x: jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype), args)
    key = (program, str(jax.tree.map(lambda v: (v.shape, str(v.dtype)), specs)))
    if key not in _PROGRAMS:
        kind, group_items = program[0], dict(program[1])
        what = "3-DOF" if int(group_items["dof"]) == 3 else group_items["missile"]
        fn = (
            _forward_queue_program(*program[1:])
            if kind == "forward"
            else jax.vmap(_reverse_program(*program[1:]))
        )
        lanes = program[5] if kind == "forward" else len(jax.tree.leaves(args)[0])
        t0 = time.perf_counter()
        if progress:
            print(
                f"tmjax.sensitivity: preparing the {kind} sensitivity program ({what}, "
                f"{len(program[3 if kind == 'forward' else 4])} parameters, {lanes} lanes; "
                "compiled once, then read from the on-disk cache) ...",
                file=sys.stderr,
                flush=True,
            )
        # through the stored program where the persistent cache is on (a warm start skips
        # tracing and XLA's compile: tmjax._compile_cache)
        with _slow_compile_alarm_silenced():
            _PROGRAMS[key] = compiled_program(f"sensitivity-{kind}", key, fn, *specs)
        if progress:
            print(
                f"tmjax.sensitivity: ready in {time.perf_counter() - t0:.0f} s",
                file=sys.stderr,
                flush=True,
            )
    return _PROGRAMS[key]


def _reverse_fields(wrt):
    return tuple(
        dict.fromkeys(
            [w for w in wrt if w in NUMERIC_FIELDS]
            + (["xtc0", "ytc0"] if {"azimuth", "distance"} & set(wrt) else [])
        )
    )


def _reverse_program(group_items, settings, outputs, wrt):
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
                per.append(
                    (-params["ytc0"] * jac["xtc0"] + params["xtc0"] * jac["ytc0"])
                    * (jnp.pi / 180.0)
                )
            elif w == "distance":
                d = jnp.sqrt(params["xtc0"] ** 2 + params["ytc0"] ** 2)
                per.append(
                    (params["xtc0"] * jac["xtc0"] + params["ytc0"] * jac["ytc0"])
                    / jnp.where(d > 0.0, d, 1.0)
                )
            else:
                per.append(jac[w])
        derivs = jnp.stack(per, axis=-1)  # (outputs, n)
        # reverse mode differentiates the discrete solver: no flag checks (module docstring)
        n_max = len(_MAXIMA)
        diagnostics = dict(
            max_kind=jnp.full(n_max, MaxKind.VERTEX),
            gap=jnp.full(n_max, jnp.inf),
            impact_sine=jnp.asarray(1.0),
        )
        return (
            {k: vals[i] for i, k in enumerate(outputs)},
            {k: derivs[i] for i, k in enumerate(outputs)},
            diagnostics,
            status,
            steps,
        )

    return one


def sensitivity(
    cases,
    outputs=_DEFAULT_OUTPUTS,
    wrt=("vmax", "r1", "utc", "z0"),
    *,
    settings: SolverSettings | None = None,
    chunk_size: int | None = None,
    mode: str = "forward",
    tie_tolerance: float = 1e-4,
    grazing_angle_deg: float = 1.0,
    tangent_tolerance: float | None = 1e-7,
    impact_time_tolerance: float = 1e-5,
    progress: bool = True,
    threads: int | None = None,
    lanes: int = SENSITIVITY_LANES,
) -> pd.DataFrame:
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
        tolerance on the tangents (forward mode; None: the tangents ride on the state's
        steps without error control, CVODES' ``errconS = False``: measured ~1e-3 relative
        on 6-DOF cases, not recommended)
    impact_time_tolerance : [s] the adaptive integration ends this long before the impact
        (a step that would reach the ground is retried to end there) and the last stretch
        is integrated in s = sqrt(z) by RK4 (forward mode). Measured on the 3-DOF case of
        tests/test_sensitivity.py that crosses r1 twice, d impact_speed / d r1 against
        finite differences: 6e-5 relative at 1e-5 s (the default), 7e-4 at 1e-3 s, 2e-3
        at 1e-2 s (the adaptive steps, error-controlled on the tangents, are the
        accurate part; 14 more steps at 1e-5 s than at 1e-3 s)
    progress : print a message while a program compiles and a progress bar over chunks
        (stderr)
    threads : chunks run concurrently on this many threads (default: one per core, as
        :func:`tmjax.simulate`); a group of cases is split over the threads when every part
        keeps at least 4 x ``lanes`` cases
    lanes : vectorised lanes of the compiled program (at least 4). Forward mode runs a
        queue of cases on them, refilling a lane as its trajectory ends (the queue engine
        of :func:`tmjax.simulate`, :func:`tmjax.solver.ensemble.solve_queue`), so N cases
        cost about N times one case's lane steps whatever their spread of lengths; the
        results of a case do not depend on N, the order or the chunking (for one
        ``lanes``). Reverse mode runs chunks of ``lanes`` cases in a vmapped loop.
    chunk_size : cases per call of the forward queue program (default and at most
        16 x ``lanes``; the progress bar moves per call); the arithmetic does not depend
        on it

    Returns
    -------
    DataFrame: the inputs, the outputs, ``d_<output>_d_<param>`` (SI per SI unit; per degree
    for angles) and the elasticities ``e_<output>_<param>`` = d ln y / d ln x (NaN where x
    or y is 0), ``status`` (of the trajectory) and ``derivative_status`` ("ok", or
    "<output>: corner|tie|grazing; ..." listing the derivatives set to NaN). Units are in
    ``df.attrs["units"]``; forward mode puts the lane efficiency (attempted steps / (lanes
    x loop iterations)) in ``df.attrs["lane_efficiency"]``.
    """
    outputs = tuple(outputs)
    wrt = tuple(wrt)
    for o in outputs:
        if o not in SENSITIVITY_OUTPUTS:
            raise ValueError(
                f"outputs: {o!r} cannot be differentiated; valid: {list(SENSITIVITY_OUTPUTS)}"
            )
    for w in wrt:
        if w not in NUMERIC_FIELDS and w not in DERIVED_PARAMETERS:
            raise ValueError(
                f"wrt: {w!r} is not a numeric case field; "
                f"valid: {list(NUMERIC_FIELDS) + list(DERIVED_PARAMETERS)}"
            )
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
    threads = default_threads() if threads is None else threads
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads: {threads!r}; must be an integer >= 1")
    if isinstance(lanes, bool) or not isinstance(lanes, int) or lanes < 1:
        raise ValueError(f"lanes: {lanes!r}; must be an integer >= 1")
    if chunk_size is not None and (
        isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1
    ):
        raise ValueError(f"chunk_size: {chunk_size!r}; must be an integer >= 1")
    jobs = []
    if mode == "forward":
        # queues of refilled lanes, as tmjax.simulate (docs/solver.md, "The queue engine"): a
        # large group is split over the threads, each part in queues of at most chunk_size
        width = max(lanes, _MIN_WIDTH)
        queue = _QUEUE_PER_LANE * width
        options = (
            ("tangent_tolerance", None if tangent_tolerance is None else float(tangent_tolerance)),
            ("impact_time_tolerance", float(impact_time_tolerance)),
        )
        for group, rows in case_groups(frame):
            parts = max(1, min(threads, len(rows) // (_SPLIT_WIDTHS * width)))
            per_part = min(chunk_size or queue, queue, -(-len(rows) // parts))
            program = ("forward", tuple(sorted(group.items())), settings, wrt, options, width)
            for target, batch, m in _padded_chunks(frame, rows, per_part, lambda _: queue):
                jobs.append((program, target, (batch, np.int32(m)), m))
    else:
        for group, target, batch, m in padded_batches(frame, lanes):
            jobs.append(
                (
                    ("reverse", tuple(sorted(group.items())), settings, outputs, wrt),
                    target,
                    (batch,),
                    m,
                )
            )
    bar = None
    if progress and len(jobs) > 1:
        from tqdm.auto import tqdm

        bar = tqdm(total=n, desc="sensitivities", unit="case", file=sys.stderr)
    # compile in this thread, before any chunk runs
    jobs = [
        (_program(program, args, progress), target, args, m) for program, target, args, m in jobs
    ]

    def run(job):
        fn, target, args, m = job
        out = jax.device_get(fn(*args))
        # forward: (outputs, (attempted steps, kink retries, ground retries) per case, loop
        # iterations); reverse: outputs
        if mode == "forward":
            counts = np.stack([np.asarray(c)[:m] for c in out[1]], axis=-1)
            return target, m, out[0], counts, int(out[2]) * width
        return target, m, out, np.zeros((m, 3), dtype=int), 0

    lane_steps = [0, 0]
    step_counts = np.zeros((n, 3), dtype=int)  # attempted, kink retries, ground retries
    with ThreadPoolExecutor(max_workers=min(threads, len(jobs))) as pool:
        for target, m, (vals, ders, diag, st, nsteps), counts, lane_iterations in pool.map(
            run, jobs
        ):
            attempted = int(np.sum(counts[:, 0]))
            step_counts[target] = counts
            flg = derivative_flags(diag, tie_tolerance, grazing_angle_deg)
            status[target] = np.asarray(st)[:m]
            steps[target] = np.asarray(nsteps)[:m]
            for o in outputs:
                values[o][target] = np.asarray(vals[o])[:m]
                derivs[o][target] = np.asarray(ders[o])[:m]
                flags[o][target] = np.asarray(flg[o])[:m]
            lane_steps[0] += attempted
            lane_steps[1] += lane_iterations
            if bar is not None:
                bar.update(m)
    if bar is not None:
        bar.close()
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
        bad = [
            f"{o}: {name}"
            for o in outputs
            for bit, name in _FLAG_NAMES.items()
            if flags[o][i] & bit
        ]
        notes.append("; ".join(bad) if bad else ("ok" if ok[i] else "-"))
    cols["derivative_status"] = notes
    df = pd.concat([frame, pd.DataFrame(cols, index=frame.index)], axis=1)
    df.attrs["units"] = units
    if mode == "forward":
        df.attrs["lane_efficiency"] = (
            lane_steps[0] / lane_steps[1] if lane_steps[1] else float("nan")
        )
        # where the attempted steps went, mean per case (docs/sensitivity.md, "What a
        # gradient costs"; plain floats, so that pandas can compare the attrs of frames)
        done = status != Status.INVALID
        df.attrs["steps_per_case"] = {
            "accepted": float(np.mean(steps[done])) if done.any() else float("nan"),
            **{
                name: float(np.mean(step_counts[done, i])) if done.any() else float("nan")
                for i, name in enumerate(("attempted", "kink_retries", "ground_retries"))
            },
        }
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


def finite_differences(
    cases,
    outputs=_DEFAULT_OUTPUTS,
    wrt=("vmax", "r1", "utc", "z0"),
    *,
    settings: SolverSettings | None = None,
    relative_step: float = 1e-3,
    extrapolate: bool = True,
    chunk_size: int = 64,
) -> pd.DataFrame:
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
