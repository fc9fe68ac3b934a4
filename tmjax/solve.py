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

__all__ = ["SolverSettings", "Status", "STATUS_NAMES", "integrate", "Solution"]


class Status:
    """Integer status codes of a trajectory (``STATUS_NAMES`` maps them to strings)."""

    OK = 0  # ground impact found
    T_MAX = 1  # flight-time limit reached before impact
    MAX_STEPS = 2  # step budget exhausted
    NONFINITE = 3  # the state became NaN/inf
    STEP_SIZE = 4  # step size fell below dtmin (collapse)
    SOLVER = 5  # any other diffrax result code
    INVALID = 6  # case rejected before integration (set by the API)


STATUS_NAMES = {
    Status.OK: "ok",
    Status.T_MAX: "t_max",
    Status.MAX_STEPS: "max_steps",
    Status.NONFINITE: "nonfinite",
    Status.STEP_SIZE: "step_size",
    Status.SOLVER: "solver_error",
    Status.INVALID: "invalid",
}

_SOLVERS = {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8}


class SolverSettings(eqx.Module):
    """Integration settings (static: a change recompiles).

    solver : "tsit5" | "dopri5" | "dopri8"
    rtol, atol : PID-controller tolerances on the SI state (RMS norm). The report used
        1e-2 absolute on non-dimensional variables (Appendix D card m); tmjax's defaults
        give outputs converged to better than 1e-4 relative (tests/test_solve.py).
    dtmax : largest step [s] (keeps the in-step sampling of maxima and the ground event fine)
    dtmin : smallest step [s] before the case is flagged ``"step_size"``
    max_steps : step budget (accepted + rejected) per trajectory
    samples : interpolant samples per step for maxima and the ground event
    loop : "checkpointed" (supports reverse-mode ``jax.grad`` with bounded memory) or "lax"
        (a plain ``lax.while_loop``: forward mode ``jax.jvp`` only)
    """

    solver: str = eqx.field(static=True, default="tsit5")
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-8)
    dtmax: float = eqx.field(static=True, default=0.05)
    dtmin: float = eqx.field(static=True, default=1e-9)
    max_steps: int = eqx.field(static=True, default=16384)
    samples: int = eqx.field(static=True, default=8)
    loop: str = eqx.field(static=True, default="checkpointed")

    def __check_init__(self):
        if self.loop not in ("checkpointed", "lax"):
            raise ValueError(f"loop: {self.loop!r}; valid: ['checkpointed', 'lax']")
        if self.solver not in _SOLVERS:
            raise ValueError(f"solver: {self.solver!r}; valid: {sorted(_SOLVERS)}")
        if not (0 < self.rtol < 1 and 0 < self.atol):
            raise ValueError("rtol must be in (0, 1) and atol > 0")
        if self.samples < 2:
            raise ValueError("samples must be >= 2")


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
    """
    # Runge-Kutta stages: diffrax's default (checkpointed) loop supports reverse mode only;
    # the plain lax loop supports forward mode (jax.jvp) only.
    solver = _SOLVERS[settings.solver](scan_kind="lax" if settings.loop == "lax" else None)
    term = diffrax.ODETerm(vector_field)
    controller = diffrax.PIDController(
        rtol=settings.rtol, atol=settings.atol, dtmax=settings.dtmax, pcoeff=0.0, icoeff=1.0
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

    def cond(carry):
        return carry["status"] < 0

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

        # ---- dense output inside the accepted step ------------------------------------
        interp = solver.interpolation_cls(t0=t, t1=t1, **dense_info)
        h = t1 - t
        ts = t + fractions * h
        ys = jax.vmap(interp.evaluate)(ts)
        ys = _where(finite, ys, jax.tree.map(lambda x: jnp.broadcast_to(x, ts.shape + x.shape), y))
        z = jax.vmap(height)(ys)
        below = z <= 0.0
        hit = keep & jnp.any(below)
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
        y_root = interp.evaluate(t_root)
        # The time derivative comes from the vector field, not from the interpolant (whose
        # derivative is a lower-order approximation): the value is unchanged (z_root ~ 0),
        # the derivatives dt*/dp and dy(t*)/dp are those of the continuous solution.
        ydot_root = vector_field(t_root, y_root, None)
        z_root, dz_dt = jax.jvp(height, (y_root,), (ydot_root,))
        # One Newton step: exact first-order dependence of the impact time on parameters.
        t_impact = t_root - z_root / jnp.where(dz_dt == 0.0, -1.0, dz_dt)
        y_impact = jax.tree.map(lambda a, b: a + b * (t_impact - t_root), y_root, ydot_root)

        # ---- running maxima (samples up to the end of the step or the impact) ---------
        t_end = jnp.where(hit, t_impact, t1)
        valid = ts <= t_end
        mon_raw = jax.vmap(monitors)(ts, ys)  # (s, k)
        y_end = _where(hit, y_impact, jax.tree.map(lambda x: x[-1], ys))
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
        shift = jnp.where(denom < 0.0, 0.5 * (fa - fc) / jnp.where(denom < 0.0, denom, -1.0), 0.0)
        shift = jnp.clip(shift, -1.0, 1.0)
        t_vertex = jax.lax.stop_gradient(ts_all[i] + shift * h / settings.samples)
        # a vertex at or beyond the impact is the impact point itself, handled below with the
        # impact time's own derivative
        vertex_inside = t_vertex < jax.lax.stop_gradient(t_end)
        t_vertex = jnp.minimum(t_vertex, jax.lax.stop_gradient(t_end))

        def monitor_at(tt, j):
            yy = interp.evaluate(tt)
            return monitors(tt, yy)[j], companions(tt, yy)

        v_vertex, c_vertex = jax.vmap(monitor_at)(t_vertex, kk)
        t_sample = jax.lax.stop_gradient(ts[best])
        v_sample, c_sample = jax.vmap(monitor_at)(t_sample, kk)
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

        saved = carry["saved"]
        if saved is not None:
            in_step = keep & (save_ts > t) & (save_ts <= t_end)
            ys_save = jax.vmap(interp.evaluate)(jnp.clip(save_ts, t, t1))
            saved = jax.tree.map(
                lambda buf, new: jnp.where(in_step.reshape((-1,) + (1,) * (buf.ndim - 1)), new, buf),
                saved,
                ys_save,
            )

        # ---- advance --------------------------------------------------------------------
        y_next = _where(keep, _where(hit, y_impact, y1_safe), y)
        t_next = jnp.where(keep, jnp.where(hit, t_impact, t1), t)
        solver_state = _where(keep, new_solver_state, carry["solver_state"])
        steps = carry["steps"] + 1
        accepted = carry["accepted"] + keep.astype(steps.dtype)
        dt = tnext_new - t_new

        status = jnp.asarray(-1)
        status = jnp.where(hit, Status.OK, status)
        status = jnp.where((status < 0) & keep & (t1 >= t_max), Status.T_MAX, status)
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
        )

    if settings.loop == "lax":
        final = jax.lax.while_loop(cond, body, carry0)
    else:
        final = eqxi.while_loop(cond, body, carry0, max_steps=settings.max_steps, kind="checkpointed")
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
    )
