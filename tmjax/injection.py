"""Injection helpers (report Section IV-A, eqs. IV-1 .. IV-7).

The 6-DOF model integrates aerodynamic injection directly (a missile at rest near the
ground is lifted by the computed wind loads), so these helpers are for setting up the
initial conditions of the other modes and for hand checks.
"""

from __future__ import annotations

import jax.numpy as jnp

from .constants import G0

__all__ = [
    "vertical_velocity_from_impulse",
    "vertical_wind_force",
    "explosive_force",
    "aerodynamic_lift_force",
    "injection_velocity_from_height",
]


def vertical_velocity_from_impulse(impulse, weight_mass, t, gravity=G0):
    """w(t) = (g0/W) int_0^t F dt - g t (eq. IV-2; solution of IV-1).

    impulse [N s], weight_mass: the missile mass m = W/g0 [kg], t [s] -> w [m/s].
    """
    return impulse / weight_mass - gravity * t


def vertical_wind_force(density, vertical_wind, drag_coefficient, area):
    """F2 = 1/2 rho_a V_z^2 C_D A (eq. IV-4) [N] (upward for an updraft)."""
    return 0.5 * density * vertical_wind * jnp.abs(vertical_wind) * drag_coefficient * area


def explosive_force(pressure_drop, area):
    """F1 = Delta p(t) A (eq. IV-5, explosive injection) [N]."""
    return pressure_drop * area


def aerodynamic_lift_force(density, u, v, lift_coefficient, area):
    """F1 = 1/2 rho_a (u^2 + v^2) C_L A (eq. IV-6, aerodynamic injection) [N]."""
    return 0.5 * density * (u * u + v * v) * lift_coefficient * area


def injection_velocity_from_height(height, gravity=G0):
    """w = (2 g z)^(1/2) (eq. IV-7): initial vertical velocity that reaches ``height`` [m].

    The report converts the equivalent injection height of an explosive (or ramp) launch
    into an initial upward velocity assuming uniform deceleration by gravity.
    """
    return jnp.sqrt(2.0 * gravity * jnp.asarray(height))
