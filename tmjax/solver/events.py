"""Root bracketing on a step's dense interpolant: the ground event and switch surfaces.

One helper, :func:`bisect`, halves a bracket of a sign change 48 times (2^-48 of a sample
spacing: below the float64 resolution of t); the ground impact adds one Newton step on
the vector field, which carries the implicit-function derivative dt*/dp = -(dz/dp)/(dz/dt)
(report TERMIN: G(1) = Z, the height of the body reference point; docs/model.md).
Bracket choice carries no derivative (``stop_gradient``): only the Newton step does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["BISECTION_STEPS", "bisect", "first_bracket", "locate_impact", "locate_crossing"]

#: halvings of a bracket: 2^-48 of a sample spacing (~1e-3 s) is ~4e-18 s
BISECTION_STEPS = 48


def bisect(same_side, lo, hi, steps: int = BISECTION_STEPS):
    """Halve the bracket [lo, hi] of a sign change ``steps`` times.

    ``same_side(t)`` is True on ``lo``'s side of the change. Returns the final (lo, hi).
    """

    def halve(_, bounds):
        a, b = bounds
        mid = 0.5 * (a + b)
        s = same_side(mid)
        return jnp.where(s, mid, a), jnp.where(s, b, mid)

    sg = jax.lax.stop_gradient
    return jax.lax.fori_loop(0, steps, halve, (sg(lo), sg(hi)))


def first_bracket(t_start, ts, flags):
    """(t_lo, t_hi) around the first sample time in ``ts`` where ``flags`` is True; the
    bracket of the first sample starts at ``t_start``. Returns the sample index too."""
    first = jnp.argmax(flags)
    t_lo = jnp.where(first == 0, t_start, ts[jnp.maximum(first - 1, 0)])
    return t_lo, ts[first], first


def locate_impact(vector_field, height, interp, t, ts, below, *, near=None, t1=None):
    """(t_impact, y_impact) of the first crossing of height = 0 within one step.

    ``ts`` are sample times of the step [t, t1] (increasing) and ``below`` flags the
    samples at or below the ground. The root is bracketed on the interpolant, then one
    Newton step on the vector field gives the time and state: the value is unchanged
    (z ~ 0 at the root) and the derivatives dt*/dp, dy(t*)/dp are those of the continuous
    solution, not of the interpolant (whose derivative is of lower order).

    ``near`` (with ``t1``): a step that ended just above the ground (the sensitivity
    path's ``impact_time_tolerance``) returns the state at ``t1`` unchanged.
    """
    t_lo, t_hi, _ = first_bracket(t, ts, below)
    lo, hi = bisect(lambda tt: height(interp.evaluate(tt)) > 0.0, t_lo, t_hi)
    t_root = jax.lax.stop_gradient(0.5 * (lo + hi))
    if near is not None:
        t_root = jnp.where(near, jax.lax.stop_gradient(t1), t_root)
    y_root = interp.evaluate(t_root)
    ydot_root = vector_field(t_root, y_root, None)
    z_root, dz_dt = jax.jvp(height, (y_root,), (ydot_root,))
    t_impact = t_root - z_root / jnp.where(dz_dt == 0.0, -1.0, dz_dt)
    y_impact = jax.tree.map(lambda a, b: a + b * (t_impact - t_root), y_root, ydot_root)
    if near is not None:
        t_impact = jnp.where(near, t_root, t_impact)
        y_impact = jax.tree.map(lambda a, b: jnp.where(near, a, b), y_root, y_impact)
    return t_impact, y_impact


def locate_crossing(switches, interp, t, ts, side, sample_values):
    """The first crossing of a switch surface within one step.

    ``sample_values`` (n, s) are the switch distances at the sample times ``ts``, ``side``
    (s,) the carried side of each surface at the step start (True: g > 0). Returns
    (crossed, j, t_cross): whether any surface is crossed, the first one, and the time
    just past it (the far end of the final bracket, so that a restart begins beyond it).
    """
    crossed_at = (sample_values > 0.0) != side[None, :]  # (n, s)
    any_j = jnp.any(crossed_at, axis=0)
    first_j = jnp.argmax(crossed_at, axis=0)
    j = jnp.argmin(jnp.where(any_j, ts[first_j], jnp.inf))
    t_lo, t_hi, _ = first_bracket(t, ts, crossed_at[:, j])
    s0 = side[j]
    _, hi = bisect(lambda tt: (switches(tt, interp.evaluate(tt))[j] > 0.0) == s0, t_lo, t_hi)
    return jnp.any(any_j), j, jax.lax.stop_gradient(hi)
