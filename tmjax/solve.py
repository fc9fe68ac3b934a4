"""Adaptive integration of a trajectory to ground impact, with true in-flight maxima.

tmjax drives diffrax's adaptive Runge-Kutta solvers (``Tsit5`` by default; ``Dopri5``,
``Dopri8``) and its ``PIDController`` step by step, in its own loop, for three reasons
that ``diffrax.diffeqsolve`` does not cover at once:

1. **True maxima of the continuous solution.** The report found max speed, max height,
   max horizontal speed and max range with G-stop functions (subroutine TERMIN). tmjax
   samples the solver's dense interpolant inside every accepted step, refines the best
   sample by a parabolic step, and keeps the running maximum in the loop carry. Memory is
   O(1) per trajectory (``SaveAt(steps=True)`` would cost N x steps). The value at the
   maximiser is evaluated with the maximiser's time held fixed (``stop_gradient``): by the
   envelope theorem its derivative is exact, so maxima are differentiable.
2. **A terminating ground event** at z = 0 of the body reference point (report TERMIN:
   G(1) = Z; MODEL_NOTES D6), located on the interpolant by bisection and one final
   Newton step that carries the implicit-function derivative dt*/dp = -(dz/dp)/(dz/dt).
3. **Per-case status** with ``throw=False`` semantics: every diffrax result code, a
   non-finite state, a collapsing step size, the step budget and the flight-time limit
   become a status code; nothing raises inside a batch.

The loop is ``equinox.internal.while_loop(kind="checkpointed")``, so the same code runs
forward, under ``vmap`` (cases finish at different times; finished cases are frozen) and
under reverse-mode ``jax.grad`` with bounded memory.

The wind field is discontinuous in w at r = r1 (the core factor 2 against ~0 outside,
MODEL_NOTES §1.2.3). The error controller rejects the step that straddles it and
shrinks the step locally; ``dtmin`` guards against collapse (status ``"step_size"``).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp

__all__ = ["SolverSettings", "Status", "STATUS_NAMES", "MaxKind", "integrate", "Solution"]

from .solver.settings import SOLVERS as _SOLVERS
from .solver.settings import STATUS_NAMES, MaxKind, SolverSettings, Status


class Solution(eqx.Module):
    """Result of :func:`integrate` for one trajectory (all arrays; batched under vmap).

    maxima : (k,) running maxima of the monitored quantities (including t = 0 and impact)
    argmax_time : (k,) times of the maxima [s]
    at_max : (k, j) the ``companions`` quantities evaluated at each maximum
    t_final : time of impact (or where integration stopped) [s]
    y_final : state there
    status : int (see :class:`Status`)
    steps, accepted : attempted and accepted steps
    saved : states at ``save_ts`` (NaN after the end), or None
    state_at_max, max_kind, second_peak : with ``record_states``: the state at each
        maximum (leading axis k), its :class:`MaxKind`, and the value of the highest
        separate local peak other than the maximum (-inf if none); else None
    """

    maxima: jnp.ndarray
    argmax_time: jnp.ndarray
    at_max: jnp.ndarray
    t_final: jnp.ndarray
    y_final: object
    status: jnp.ndarray
    steps: jnp.ndarray
    accepted: jnp.ndarray
    saved: object
    state_at_max: object = None
    max_kind: object = None
    second_peak: object = None


#: a step landed on a predicted kink ends this fraction of its length past it, so that
#: the kink lies in the step's last sliver (error ~ fraction^2), not just ahead of it
_KINK_OVERSHOOT = 1e-3
#: changes of a signed kink distance (deg, m or unit-vector components) at or below this
#: over a step are rounding noise, not a crossing
_KINK_NOISE = 1e-12


def _all_finite(tree):
    leaves = jax.tree.leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def _where(pred, a, b):
    return jax.tree.map(lambda x, y: jnp.where(pred, x, y), a, b)


def integrate(
    vector_field,
    y0,
    *,
    t_max,
    settings: SolverSettings,
    height,
    monitors,
    companions,
    save_ts=None,
    norm=None,
    switches=None,
    on_switch=None,
    kinks=None,
    jumps=None,
    record_states=False,
    impact_time_tolerance=None,
) -> Solution:
    """Integrate ``dy/dt = vector_field(t, y)`` from t = 0 until ``height(y) = 0`` or t_max.

    Parameters
    ----------
    vector_field : callable (t, y, args) -> dy/dt (pytrees)
    y0 : initial state pytree
    t_max : float  flight-time limit [s]
    height : callable y -> height of the event point [m]; the run ends where it reaches 0
    monitors : callable (t, y) -> (k,) quantities whose maxima are wanted
    companions : callable (t, y) -> (j,) quantities recorded at each maximum
    save_ts : optional (n,) times at which to record the state (for time histories)
    norm : optional error norm for the step-size controller (default: RMS over the state);
        :mod:`tmjax.sensitivity` passes one that also controls the error of the tangents
    switches : optional callable (t, y) -> (s,) signed distances to surfaces where the
        vector field is discontinuous. A step that crosses one is cut at the crossing
        (located by bisection on the interpolant), where ``on_switch`` may reset the state,
        and the solver restarts there. Without it such discontinuities are handled by
        step rejection only (the default for :func:`tmjax.simulate`).
    on_switch : callable (t, y, j, sign_before) -> y, applied at a crossing of switch j
    kinks : optional callable (t, y) -> (s,) signed distances to surfaces where the vector
        field is continuous but kinked (table nodes, profile switches), used only to
        choose step sizes (no event location, no restart): a *rejected* trial step whose
        end lies across a surface from its start is retried as the step that ends where
        the surface is crossed (linear estimate between the two signed distances), instead
        of by the controller's order-5 shrink. The linearly interpolated tables kink the
        moments at every node; a step straddling one has an error ~ h^2 that the order-5
        shrink needs up to 8 rejections to clear (``benchmarks/throughput.py``, README).
        Correctness never depends on it: every step is still accepted only by the error
        test, and a missed crossing (two in one step) falls back to the controller.
    jumps : optional callable (t, y) -> (r,) signed distances to surfaces where the vector
        field jumps (the wind at r = r1, r0). The kink distances jump there too (the
        attitude of the relative wind does), so a step that starts on one or crosses one
        is left to the controller: a case released exactly on r = r1 (Table 4-2 run 9)
        otherwise read a fake node crossing at every retry and ended at dtmin.
    impact_time_tolerance : optional [s]; an accepted step that ends with the estimated
        time to impact -z/(dz/dt) below it ends the flight there, *above* the ground
        (``t_final``, ``y_final`` are that state: the caller maps it to z = 0).
        For the sensitivities: near the ground the inflow grows as sqrt(z), so error
        control on the tangents shrinks the steps geometrically and would never reach z = 0
    record_states : also return the state at each maximum (``state_at_max``), the kind
        of each maximum and the second-highest separate local peak (for sensitivities)
    """
    # Runge-Kutta stages: diffrax's default (checkpointed) loop supports reverse mode only;
    # the plain lax loop supports forward mode (jax.jvp) only.
    solver = _SOLVERS[settings.solver](scan_kind="lax" if settings.loop == "lax" else None)
    term = diffrax.ODETerm(vector_field)
    # With none of the sensitivity options, the ground impact is located once, after the
    # loop, on the interpolant of the step that reached the ground (kept in the carry):
    # the bisection and the vector-field evaluation at the root then run once per
    # trajectory instead of in every step (under vmap a lax.cond would run both branches).
    deferred = switches is None and impact_time_tolerance is None and not record_states

    controller = diffrax.PIDController(
        rtol=settings.rtol, atol=settings.atol, dtmax=settings.dtmax, pcoeff=0.0, icoeff=1.0,
        **({} if norm is None else {"norm": norm}),
    )
    t0 = jnp.asarray(0.0)
    t_max = jnp.asarray(t_max, dtype=t0.dtype)
    error_order = solver.error_order(term)
    tnext, ctrl_state = controller.init(term, t0, t_max, y0, None, None, solver.func, error_order)
    tnext = jnp.minimum(tnext, t_max)
    solver_state = solver.init(term, t0, tnext, y0, None)

    m0 = monitors(t0, y0)
    c0 = companions(t0, y0)
    k = m0.shape[0]
    fractions = jnp.linspace(0.0, 1.0, settings.samples + 1)[1:]

    if save_ts is not None:
        save_ts = jnp.asarray(save_ts)
        saved0 = jax.tree.map(lambda x: jnp.full((save_ts.shape[0],) + x.shape, jnp.nan), y0)
        saved0 = jax.tree.map(
            lambda buf, x: jnp.where(
                (save_ts == 0.0).reshape((-1,) + (1,) * x.ndim), x[None], buf
            ),
            saved0,
            y0,
        )
    else:
        saved0 = None

    carry0 = dict(
        t=t0,
        y=y0,
        tnext=tnext,
        solver_state=solver_state,
        ctrl_state=ctrl_state,
        made_jump=jnp.asarray(False),
        maxima=m0,
        argmax_time=jnp.zeros(k, dtype=t0.dtype),
        at_max=jnp.broadcast_to(c0, (k,) + c0.shape),
        status=jnp.asarray(-1),  # -1: running
        steps=jnp.asarray(0),
        accepted=jnp.asarray(0),
        saved=saved0,
    )
    if deferred:
        # the last step's interpolation data (placeholder: a constant interpolant at y0)
        shapes = jax.eval_shape(lambda: solver.step(term, t0, tnext, y0, None, solver_state, False))[2]
        carry0["dense"] = {
            key: y0 if key in ("y0", "y1") else jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), v)
            for key, v in shapes.items()
        }
        carry0["t1"] = tnext
    if kinks is not None:
        carry0["kink_g"] = jax.lax.stop_gradient(kinks(t0, y0))  # signed distances at the current state
        if jumps is not None:
            carry0["jump_g"] = jax.lax.stop_gradient(jumps(t0, y0))
    if switches is not None:
        # The side of each switch surface is carried, not recomputed from g(t, y): after a
        # restart at a crossing, g(t_cross) is O(rounding) and its recomputed sign may
        # disagree with the bisection's, which would re-detect the same crossing at every
        # step with 2^-48 progress (found under vmap, whose fused code rounds differently).
        carry0["side"] = switches(t0, y0) > 0.0
    if record_states:
        # a maximum at t = 0 is a peak only if the monitor starts out decreasing
        _, m0_rate = jax.jvp(lambda tt, yy: monitors(tt, yy), (t0, y0), (jnp.ones_like(t0), vector_field(t0, y0, None)))
        carry0.update(
            state_at_max=jax.tree.map(lambda x: jnp.broadcast_to(x, (k,) + x.shape), y0),
            max_kind=jnp.full(k, MaxKind.START),
            peak_value=jnp.where(m0_rate < 0.0, m0, -jnp.inf),
            peak_time=jnp.zeros(k, dtype=t0.dtype),
            second_peak=jnp.full(k, -jnp.inf, dtype=t0.dtype),
        )

    def impact(t, t1, ts, below, interp, near):
        """(t_impact, y_impact) from the first sample at or below the ground."""
        first = jnp.argmax(below)
        t_lo = jnp.where(first == 0, t, ts[jnp.maximum(first - 1, 0)])
        t_hi = ts[first]

        def z_of(tt):
            return height(interp.evaluate(tt))

        def bisect(_, bounds):
            lo, hi = bounds
            mid = 0.5 * (lo + hi)
            up = z_of(mid) > 0.0
            return jnp.where(up, mid, lo), jnp.where(up, hi, mid)

        lo, hi = jax.lax.fori_loop(
            0, 48, bisect, (jax.lax.stop_gradient(t_lo), jax.lax.stop_gradient(t_hi))
        )
        t_root = jax.lax.stop_gradient(0.5 * (lo + hi))
        if near is not None:
            t_root = jnp.where(near, jax.lax.stop_gradient(t1), t_root)
        y_root = interp.evaluate(t_root)
        # The time derivative comes from the vector field, not from the interpolant (whose
        # derivative is a lower-order approximation): the value is unchanged (z_root ~ 0),
        # the derivatives dt*/dp and dy(t*)/dp are those of the continuous solution.
        ydot_root = vector_field(t_root, y_root, None)
        z_root, dz_dt = jax.jvp(height, (y_root,), (ydot_root,))
        # One Newton step: exact first-order dependence of the impact time on parameters.
        t_impact = t_root - z_root / jnp.where(dz_dt == 0.0, -1.0, dz_dt)
        y_impact = jax.tree.map(lambda a, b: a + b * (t_impact - t_root), y_root, ydot_root)
        if impact_time_tolerance is not None:
            # ended early: return the state above the ground; the caller maps it to z = 0
            t_impact = jnp.where(near, t_root, t_impact)
            y_impact = _where(near, y_root, y_impact)
        return t_impact, y_impact

    def step_maxima(carry, keep, t, y, h, ts, ys, interp, t_end, y_end):
        """Running maxima updated with the samples of one step [t, t_end] and its end point."""
        valid = ts <= t_end
        mon_raw = jax.vmap(monitors)(ts, ys)  # (s, k)
        mon_end = monitors(t_end, y_end)
        mon = jnp.where(valid[:, None], mon_raw, -jnp.inf)
        best = jnp.argmax(mon, axis=0)  # (k,)
        # parabolic refinement through the best sample and its neighbours; samples at the
        # step start (the current state) and at the interior points
        ts_all = jnp.concatenate([t[None], ts])
        m_all = jnp.concatenate([monitors(t, y)[None], mon_raw])  # (s+1, k)
        i = jnp.clip(best + 1, 1, settings.samples - 1)  # index into ts_all
        kk = jnp.arange(k)
        fa, fb, fc = m_all[i - 1, kk], m_all[i, kk], m_all[i + 1, kk]
        denom = fa - 2.0 * fb + fc
        shift_raw = jnp.where(denom < 0.0, 0.5 * (fa - fc) / jnp.where(denom < 0.0, denom, -1.0), 2.0)
        shift = jnp.clip(shift_raw, -1.0, 1.0)
        t_vertex = jax.lax.stop_gradient(ts_all[i] + shift * h / settings.samples)
        # a vertex at or beyond the impact is the impact point itself, handled below with the
        # impact time's own derivative
        vertex_inside = t_vertex < jax.lax.stop_gradient(t_end)
        t_vertex = jnp.minimum(t_vertex, jax.lax.stop_gradient(t_end))

        def monitor_at(tt, j):
            yy = interp.evaluate(tt)
            return monitors(tt, yy)[j], companions(tt, yy), yy

        v_vertex, c_vertex, y_vertex = jax.vmap(monitor_at)(t_vertex, kk)
        t_sample = jax.lax.stop_gradient(ts[best])
        v_sample, c_sample, y_sample = jax.vmap(monitor_at)(t_sample, kk)
        v_sample = jnp.where(valid[best], v_sample, -jnp.inf)
        v_vertex = jnp.where(jnp.isfinite(v_vertex) & vertex_inside, v_vertex, -jnp.inf)
        use_vertex = v_vertex > v_sample
        v_step = jnp.where(use_vertex, v_vertex, v_sample)
        t_step = jnp.where(use_vertex, t_vertex, t_sample)
        c_step = jnp.where(use_vertex[:, None], c_vertex, c_sample)
        # the impact point itself
        c_end = companions(t_end, y_end)
        end_better = mon_end >= v_step
        v_step = jnp.where(end_better, mon_end, v_step)
        t_step = jnp.where(end_better, t_end, t_step)
        c_step = jnp.where(end_better[:, None], c_end[None, :], c_step)

        improve = keep & (v_step > carry["maxima"])
        maxima = jnp.where(improve, v_step, carry["maxima"])
        argmax_time = jnp.where(improve, t_step, carry["argmax_time"])
        at_max = jnp.where(improve[:, None], c_step, carry["at_max"])
        return dict(
            maxima=maxima, argmax_time=argmax_time, at_max=at_max, improve=improve, best=best, i=i,
            shift_raw=shift_raw, use_vertex=use_vertex, end_better=end_better, v_step=v_step,
            t_step=t_step, y_vertex=y_vertex, y_sample=y_sample,
        )

    def save_step(saved, keep, t, t1, t_end, interp):
        in_step = keep & (save_ts > t) & (save_ts <= t_end)
        ys_save = jax.vmap(interp.evaluate)(jnp.clip(save_ts, t, t1))
        return jax.tree.map(
            lambda buf, new: jnp.where(in_step.reshape((-1,) + (1,) * (buf.ndim - 1)), new, buf),
            saved,
            ys_save,
        )

    def cond(carry):
        return carry["status"] < 0

    def kink_step(carry, keep, finite, t, t1, y1_safe, tnext_new):
        """Next step end with ``kinks`` (see its docstring), and the distances to carry.

        Step-size choices carry no derivative (as the controller's stop_gradient on the
        error); without it the unselected infinite branches make reverse mode NaN.
        """
        g_start, g_end = carry["kink_g"], jax.lax.stop_gradient(kinks(t1, y1_safe))
        h = jax.lax.stop_gradient(t1 - t)
        # a distance that only moves at rounding level (a body flying exactly in a
        # symmetry plane has a fold distance of +-1e-17) crosses nothing
        moving = jnp.abs(g_end - g_start) > _KINK_NOISE
        state = {"kink_g": jnp.where(keep, g_end, g_start)}
        if jumps is not None:
            # the distances are continuous along this step only if no jump lies on it
            j_start, j_end = carry["jump_g"], jax.lax.stop_gradient(jumps(t1, y1_safe))
            moving = moving & jnp.all((j_start != 0.0) & ((j_start > 0.0) == (j_end > 0.0)))
            state["jump_g"] = jnp.where(keep, j_end, j_start)
        # (1) retry a rejected step that straddles a kink as the step that ends there, only
        # within the controller's own range of shrink factors: a crossing closer to the
        # start than factormin is left in a sliver whose error ~ fraction^2 is small (never
        # shrinking faster than the controller keeps steps from collapsing where a distance
        # hovers at zero); one beyond its safety factor is cut off anyway
        across = moving & ((g_start > 0.0) != (g_end > 0.0))
        fraction = jnp.min(jnp.where(across, g_start / jnp.where(across, g_start - g_end, 1.0), jnp.inf))
        retry = ~keep & finite & (fraction >= controller.factormin) & (fraction <= controller.safety)
        tnext_new = jnp.where(retry, t + fraction * h, tnext_new)
        # (2) after an accepted step, cut the controller's growth so that the next step
        # lands just past the nearest kink ahead (each distance extrapolated at this step's
        # mean rate). Landing never shortens a step below the one just taken: where a
        # distance touches zero tangentially (alpha peaking at a table node) the predicted
        # crossing halves at every step and landings would collapse the step size; kinks
        # closer than that are left to (1).
        rate = (g_end - g_start) / h
        ahead = jnp.where(moving & (rate * g_end < 0.0), -g_end / jnp.where(rate == 0.0, 1.0, rate), jnp.inf)
        nearest = jnp.min(jnp.where(ahead >= h, ahead, jnp.inf))
        land = keep & (nearest < tnext_new - t1)
        tnext_new = jnp.where(land, jnp.minimum(t1 + nearest * (1.0 + _KINK_OVERSHOOT), t_max), tnext_new)
        return tnext_new, state

    def body(carry):
        t, y, t1 = carry["t"], carry["y"], carry["tnext"]
        y1, y_err, dense_info, new_solver_state, solver_result = solver.step(
            term, t, t1, y, None, carry["solver_state"], carry["made_jump"]
        )
        finite = _all_finite(y1) & _all_finite(y_err)
        # A non-finite trial step is rejected (error = inf), so the controller shrinks h.
        y_err = jax.tree.map(lambda e: jnp.where(finite, e, jnp.inf), y_err)
        y1_safe = _where(finite, y1, y)
        keep, t_new, tnext_new, made_jump, ctrl_state, ctrl_result = controller.adapt_step_size(
            t, t1, y, y1_safe, None, y_err, error_order, carry["ctrl_state"]
        )
        keep = keep & finite
        tnext_new = jnp.minimum(tnext_new, t_max)
        kink_state = {}
        if kinks is not None:
            tnext_new, kink_state = kink_step(carry, keep, finite, t, t1, y1_safe, tnext_new)

        # ---- dense output inside the accepted step ------------------------------------
        interp = solver.interpolation_cls(t0=t, t1=t1, **dense_info)
        h = t1 - t
        ts = t + fractions * h
        ys = jax.vmap(interp.evaluate)(ts)
        ys = _where(finite, ys, jax.tree.map(lambda x: jnp.broadcast_to(x, ts.shape + x.shape), y))
        z = jax.vmap(height)(ys)
        below = z <= 0.0
        hit = keep & jnp.any(below)
        if impact_time_tolerance is not None:
            z_rate = (z[-1] - z[-2]) * settings.samples / h
            near = keep & ~hit & (z_rate < 0.0) & (z[-1] > 0.0) & (z[-1] <= -impact_time_tolerance * z_rate)
            hit = hit | near
        if deferred:
            # the impact is located after the loop, on this step's interpolant (kept in
            # the carry): the loop ends with this step, so nothing below depends on it
            t_impact, y_impact = t1, jax.tree.map(lambda x: x[-1], ys)
        else:
            t_impact, y_impact = impact(t, t1, ts, below, interp, near if impact_time_tolerance is not None else None)

        # ---- crossings of discontinuity surfaces (optional) ------------------------------
        if switches is not None:
            side0 = carry["side"]  # (s,)
            crossed_at = (jax.vmap(switches)(ts, ys) > 0.0) != side0[None, :]  # (n, s)
            any_j = jnp.any(crossed_at, axis=0)
            first_j = jnp.argmax(crossed_at, axis=0)
            j_star = jnp.argmin(jnp.where(any_j, ts[first_j], jnp.inf))
            f_j = first_j[j_star]
            s0 = side0[j_star]

            def g_of(tt):
                return switches(tt, interp.evaluate(tt))[j_star]

            def bisect_switch(_, bounds):
                lo, hi = bounds
                mid = 0.5 * (lo + hi)
                same = (g_of(mid) > 0.0) == s0
                return jnp.where(same, mid, lo), jnp.where(same, hi, mid)

            c_lo = jnp.where(f_j == 0, t, ts[jnp.maximum(f_j - 1, 0)])
            _, c_hi = jax.lax.fori_loop(
                0, 48, bisect_switch, (jax.lax.stop_gradient(c_lo), jax.lax.stop_gradient(ts[f_j]))
            )
            # the far side of the bracket: the restarted step begins past the surface
            t_cross = jax.lax.stop_gradient(c_hi)
            cross = keep & jnp.any(any_j) & ~(hit & (t_impact <= t_cross))
            hit = hit & ~cross
            y_cross = interp.evaluate(t_cross)
        else:
            cross = jnp.asarray(False)

        # ---- running maxima (samples up to the end of the step or the impact) ---------
        end_hit = jnp.asarray(False) if deferred else hit
        t_end = jnp.where(end_hit, t_impact, t1)
        y_end = _where(end_hit, y_impact, jax.tree.map(lambda x: x[-1], ys))
        if switches is not None:
            t_end = jnp.where(cross, t_cross, t_end)
            y_end = _where(cross, y_cross, y_end)
        mx = step_maxima(carry, keep & ~hit if deferred else keep, t, y, h, ts, ys, interp, t_end, y_end)
        maxima, argmax_time, at_max = mx["maxima"], mx["argmax_time"], mx["at_max"]
        records = dict(kink_state)
        if record_states:
            end_better, use_vertex, y_vertex, y_sample = mx["end_better"], mx["use_vertex"], mx["y_vertex"], mx["y_sample"]
            shift_raw, i, best, v_step, t_step, improve = (
                mx["shift_raw"], mx["i"], mx["best"], mx["v_step"], mx["t_step"], mx["improve"]
            )

            def per_k(mask, a, b):
                return jax.tree.map(lambda x, y_: jnp.where(mask.reshape((-1,) + (1,) * (x.ndim - 1)), x, y_), a, b)

            y_end_k = jax.tree.map(lambda x: jnp.broadcast_to(x, (k,) + x.shape), y_end)
            state_step = per_k(end_better, y_end_k, per_k(use_vertex, y_vertex, y_sample))
            end_kind = jnp.where(hit, MaxKind.END, MaxKind.SAMPLE)  # a max at a crossing is a corner
            kind_step = jnp.where(end_better, end_kind, jnp.where(use_vertex, MaxKind.VERTEX, MaxKind.SAMPLE))
            # separate local peaks (smooth interior vertices and the impact), for tie detection
            smooth_vertex = use_vertex & (jnp.abs(shift_raw) < 1.0) & (i == best + 1)
            candidate = keep & jnp.where(end_better, hit, smooth_vertex)
            p_val, p_time, second = carry["peak_value"], carry["peak_time"], carry["second_peak"]
            same_peak = jnp.abs(t_step - p_time) <= 2.0 * h
            higher = v_step > p_val
            second = jnp.where(candidate & ~same_peak & higher, p_val, second)
            second = jnp.where(candidate & ~same_peak & ~higher, jnp.maximum(second, v_step), second)
            p_time = jnp.where(candidate & higher, t_step, p_time)
            p_val = jnp.where(candidate & higher, v_step, p_val)
            records.update(
                state_at_max=per_k(improve, state_step, carry["state_at_max"]),
                max_kind=jnp.where(improve, kind_step, carry["max_kind"]),
                peak_value=p_val,
                peak_time=p_time,
                second_peak=second,
            )

        saved = carry["saved"]
        if saved is not None:
            saved = save_step(saved, keep & ~hit if deferred else keep, t, t1, t_end, interp)

        # ---- advance --------------------------------------------------------------------
        dt = tnext_new - t_new  # the controller's next step size
        if deferred:  # a step that reaches the ground is finished after the loop
            y_next = _where(keep & ~hit, y1_safe, y)
            t_next = jnp.where(keep & ~hit, t1, t)
            records.update(dense=dense_info, t1=t1)
        else:
            y_next = _where(keep, _where(hit, y_impact, y1_safe), y)
            t_next = jnp.where(keep, jnp.where(hit, t_impact, t1), t)
        if switches is not None:
            y_switched = on_switch(t_cross, y_cross, j_star, s0) if on_switch is not None else y_cross
            y_next = _where(cross, y_switched, y_next)
            t_next = jnp.where(cross, t_cross, t_next)
            made_jump = made_jump | cross  # restart: the first stage is re-evaluated
            tnext_new = jnp.where(cross, jnp.minimum(t_cross + (tnext_new - t_new), t_max), tnext_new)
            records["side"] = jnp.where(cross & (jnp.arange(side0.shape[0]) == j_star), ~side0, side0)
        solver_state = _where(keep, new_solver_state, carry["solver_state"])
        steps = carry["steps"] + 1
        accepted = carry["accepted"] + keep.astype(steps.dtype)

        status = jnp.asarray(-1)
        status = jnp.where(hit, Status.OK, status)
        status = jnp.where((status < 0) & keep & ~cross & (t1 >= t_max), Status.T_MAX, status)
        bad = (solver_result != diffrax.RESULTS.successful) | (
            ctrl_result != diffrax.RESULTS.successful
        )
        status = jnp.where((status < 0) & bad, Status.SOLVER, status)
        status = jnp.where(
            (status < 0) & ~keep & ~finite & (dt < settings.dtmin), Status.NONFINITE, status
        )
        status = jnp.where((status < 0) & (dt < settings.dtmin), Status.STEP_SIZE, status)
        status = jnp.where((status < 0) & (steps >= settings.max_steps), Status.MAX_STEPS, status)
        return dict(
            t=t_next,
            y=y_next,
            tnext=tnext_new,
            solver_state=solver_state,
            ctrl_state=ctrl_state,
            made_jump=made_jump,
            maxima=maxima,
            argmax_time=argmax_time,
            at_max=at_max,
            status=status,
            steps=steps,
            accepted=accepted,
            saved=saved,
            **records,
        )

    if settings.loop == "lax":
        final = jax.lax.while_loop(cond, body, carry0)
    else:
        final = eqxi.while_loop(cond, body, carry0, max_steps=settings.max_steps, kind="checkpointed")
    if deferred:
        # ---- the ground impact, in the step that reached the ground ----------------------
        hit = final["status"] == Status.OK
        t_s, y_s = final["t"], final["y"]  # the start of that step (not advanced)
        t1_s = jnp.where(hit, final["t1"], t_s + 1.0)
        fallback = jax.tree.map(lambda x: jnp.zeros_like(x), final["dense"])
        fallback.update(y0=y_s, y1=y_s)
        interp = solver.interpolation_cls(t0=t_s, t1=t1_s, **_where(hit, final["dense"], fallback))
        h = t1_s - t_s
        ts = t_s + fractions * h
        ys = jax.vmap(interp.evaluate)(ts)
        below = jax.vmap(height)(ys) <= 0.0
        t_impact, y_impact = impact(t_s, t1_s, ts, below, interp, None)
        mx = step_maxima(final, hit, t_s, y_s, h, ts, ys, interp, t_impact, y_impact)
        final = dict(
            final,
            maxima=mx["maxima"],
            argmax_time=mx["argmax_time"],
            at_max=mx["at_max"],
            t=jnp.where(hit, t_impact, t_s),
            y=_where(hit, y_impact, y_s),
        )
        if final["saved"] is not None:
            final["saved"] = save_step(final["saved"], hit, t_s, t1_s, t_impact, interp)
    status = jnp.where(final["status"] < 0, Status.MAX_STEPS, final["status"])
    return Solution(
        maxima=final["maxima"],
        argmax_time=final["argmax_time"],
        at_max=final["at_max"],
        t_final=final["t"],
        y_final=final["y"],
        status=status,
        steps=final["steps"],
        accepted=final["accepted"],
        saved=final["saved"],
        state_at_max=final.get("state_at_max"),
        max_kind=final.get("max_kind"),
        second_peak=final.get("second_peak"),
    )
