"""The improved near-ground tornado wind field of the 1978 EPRI/JPL report.

References
----------
[1] Redmann, G.H., Radbill, J.R., Marte, J.E., Dergarabedian, P., Fendell, F.E.,
    "Wind Field and Trajectory Models for Tornado-Propelled Objects", EPRI NP-748
    (JPL, 1978). Section I-B (eqs. I-1, I-2), Section II-B-1 (eqs. II-1 .. II-4).

Everything here is dimensional SI (lengths in m, speeds in m/s); the report's
dimensionless forms (x/r1, v/V_max, gamma_bar = gamma*r1) are algebraically identical.

OCR corrections applied (each verified against the report text; the evidence is in
docs/model.md §wind-field):

* gamma_bar = gamma * r1 (the code line ``GAMMAB = R1FT*SQRT(5*COMEGA/(3*NU))``); the
  text's "gamma_bar = gamma / r1" (line 512) is dimensionally wrong (§gamma-bar).
* w is taken from eq. II-3 with the garbled "=" read as "-" in both places
  (w_hat(p) = [u_hat(p) - 1/2 asin(exp(-gamma p) - v_hat(p))]/gamma, and the upper branch
  w(z) = w_hat(p_H(z)) - w_hat(p_H(alpha)) + w(alpha)); I-2's alpha/beta prefactor and its
  sign typo are not used (§vertical-velocity).
* w is multiplied by the radial factor (1/r)dPsi/dr (2 in the core, -2/(r0^2-1) outside;
  the code's PSIROR), which II-1 omits but I-1 and the code contain (§vertical-velocity).
* Outside the core the circulation is Psi = (r0^2 - r^2)/(r0^2 - 1), without the square
  root printed in II-1 (the code's PSIOR; PSIROR is its derivative). Selectable with
  ``Tornado(sqrt_psi=True)`` (§psi-outer).
* The translation factor is 1 - exp(-beta gamma z / alpha) (the code comment); the
  printed exp(+...) (line 525) is a sign typo (§translation-factor).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .constants import (
    DEFAULT_ALPHA,
    DEFAULT_BETA,
    DEFAULT_LATITUDE_DEG,
    DEFAULT_NU0,
    OMEGA_EARTH,
)
from .units import MILE, MPH

__all__ = [
    "WindField",
    "Tornado",
    "eddy_viscosity",
    "gamma",
    "outer_radius",
    "profile_argument",
    "azimuthal_profile",
    "radial_profile",
    "vertical_profile",
    "translation_factor",
    "radial_structure",
    "stationary_wind",
    "storm_centre",
    "wind_velocity",
    "discontinuity_distances",
    "kink_heights",
]


class WindField(eqx.Module):
    """The interface every wind field implements (an ``eqx.Module``: a pytree whose array
    leaves may be traced, batched and differentiated).

    The equations of motion (:mod:`tmjax.dynamics`) call only these three methods, so any
    field flies through the solver, :func:`tmjax.simulate`, :func:`tmjax.trajectory`,
    sweeps, :mod:`tmjax.sensitivity` and :mod:`tmjax.worst_case` unchanged. Built-in
    fields: :class:`Tornado` (the report's, default) and those of :mod:`tmjax.fields`
    (Rankine vortex, uniform wind, user callables); docs/wind_fields_and_missiles.md.

    Methods
    -------
    velocity(t, x) -> (3,)
        Inertial wind vector [m/s] at time t [s] and position x (3,) [m] (x east, y north,
        z up).
    discontinuity_distances(t, x) -> (k,)
        Signed distances [m] to the surfaces where the wind *jumps* (k may be 0). The
        integrator stops on them and the sensitivities jump there; see
        :meth:`discontinuity_normal`.
    kink_distances(t, x) -> (m,)
        Signed distances [m] to the surfaces where the wind is continuous but not smooth
        (m may be 0); the solver lands its steps on them.
    discontinuity_normal(t, x, j) -> ((3,), length)
        Unit normal of jump surface j at x and a length scale of the field [m]: the
        sensitivities evaluate the vector field on both sides by nudging the state
        1e-7 x length along it. Default: the normalised position gradient of
        ``discontinuity_distances(t, x)[j]`` and 1 m.
    """

    def velocity(self, t, x):
        raise NotImplementedError(f"{type(self).__name__}.velocity(t, x) is not implemented")

    def discontinuity_distances(self, t, x):
        return jnp.zeros((0,), dtype=jnp.result_type(float))

    def kink_distances(self, t, x):
        return jnp.zeros((0,), dtype=jnp.result_type(float))

    def discontinuity_normal(self, t, x, j):
        x = jnp.asarray(x)
        if jax.eval_shape(lambda p: self.discontinuity_distances(t, p), x).shape[0] == 0:
            # no jump surface (the models' placeholder distance never crosses): unused
            return jnp.array([0.0, 0.0, 1.0]), jnp.asarray(1.0)
        grad = jax.grad(lambda p: self.discontinuity_distances(t, p)[j])(x)
        return grad / jnp.sqrt(jnp.sum(grad * grad) + 1e-300), jnp.asarray(1.0)


class Tornado(WindField):
    """Parameters of the moving near-ground tornado (a pytree; every field may be traced).

    The report's field (Section II-B-1) behind the :class:`WindField` interface:
    ``velocity`` is :func:`wind_velocity`, ``discontinuity_distances`` is
    :func:`discontinuity_distances` (r = r1, r = r0), ``kink_distances`` is
    :func:`kink_heights` (z = alpha).

    Attributes
    ----------
    vmax : float
        Maximum tangential wind speed V_max, reached at r = r1 aloft. [m/s]
    r1 : float
        Core radius (radius of maximum wind). [m]
    utc, vtc : float
        Storm-centre translation velocity, east and north components. [m/s]
    xtc0, ytc0 : float
        Storm-centre position at t = 0 relative to the inertial origin (the injection
        point of the trajectory cases). [m]
    latitude : float
        Latitude phi, giving the local vorticity Omega = Omega_e sin(phi). The report never
        states it; the default 35 deg: docs/model.md §latitude. [deg]
    nu0 : float
        Eddy viscosity aloft nu_0 (the report's NUF2PS). [m^2/s]
    alpha, beta : float
        Lengths of the eddy-viscosity profile (Fig. 1-1). [m]
    omega_earth : float
        Earth's rotation rate Omega_e (report code value by default). [rad/s]
    sqrt_psi : bool (static)
        Use II-1's printed Psi = sqrt((r0^2-r^2)/(r0^2-1)) outside the core instead of
        the code's Psi = (r0^2-r^2)/(r0^2-1) (default False; the difference is < 2e-4
        for r/r1 <= 3).
    """

    vmax: float = 225.0 * MPH
    r1: float = 0.1 * MILE
    utc: float = 30.0 * MPH
    vtc: float = 0.0
    xtc0: float = 0.0
    ytc0: float = 0.0999 * MILE
    latitude: float = DEFAULT_LATITUDE_DEG
    nu0: float = DEFAULT_NU0
    alpha: float = DEFAULT_ALPHA
    beta: float = DEFAULT_BETA
    omega_earth: float = OMEGA_EARTH
    sqrt_psi: bool = eqx.field(static=True, default=False)

    def velocity(self, t, x):
        """:func:`wind_velocity` (eq. II-1 .. II-3 with the storm translation)."""
        return wind_velocity(x, t, self)

    def discontinuity_distances(self, t, x):
        """:func:`discontinuity_distances`: (r - r1, r - r0) about the moving centre."""
        return discontinuity_distances(x, t, self)

    def kink_distances(self, t, x):
        """:func:`kink_heights`: z - alpha (switch between the forms of eq. II-3)."""
        return kink_heights(x, self)

    def discontinuity_normal(self, t, x, j):
        """Horizontal radial direction from the moving centre (both surfaces are vertical
        cylinders about it) and the core radius r1."""
        xc, yc = storm_centre(t, self)
        radial = jnp.stack([x[0] - xc, x[1] - yc, 0.0 * xc])
        return radial / jnp.sqrt(jnp.sum(radial**2) + 1e-300), self.r1


def _safe_sqrt(x):
    """sqrt(x) for x >= 0 with a finite (zero) derivative at x = 0.

    Used where the physical profile has an infinite slope at the ground (u_hat ~ -sqrt(z)
    as z -> 0, eq. II-2), so that gradients at z = 0 are finite rather than NaN.
    """
    positive = x > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def eddy_viscosity(z, tornado: Tornado):
    """Altitude-dependent eddy viscosity nu(z) [m^2/s] (Section I-B, Fig. 1-1).

    nu(z) = nu_0 [ z / ((z + beta)(1 - exp(-z/alpha))) ]^2, so that nu -> nu_0 aloft and
    nu -> nu_0 (alpha/beta)^2 at the ground (1.68e-4 ft^2/s for the defaults).

    Parameters
    ----------
    z : array
        Height above ground. [m]
    """
    z = jnp.maximum(jnp.asarray(z), 0.0)
    a = tornado.alpha
    small = z < 1e-6 * a
    zs = jnp.where(small, 1.0, z)
    # z / (1 - exp(-z/alpha)) -> alpha (1 + z/(2 alpha)) as z -> 0
    ratio = jnp.where(small, a + 0.5 * z, zs / (-jnp.expm1(-zs / a)))
    return tornado.nu0 * (ratio / (z + tornado.beta)) ** 2


def gamma(tornado: Tornado):
    """Vertical scale gamma = (5 Omega / (3 nu_0))^(1/2) [1/m] with Omega = Omega_e sin(phi).

    (Section II-B-1; the report's gamma_bar = gamma r1, see the module docstring.)
    """
    omega = tornado.omega_earth * jnp.sin(jnp.deg2rad(tornado.latitude))
    return jnp.sqrt(5.0 * omega / (3.0 * tornado.nu0))


def outer_radius(tornado: Tornado):
    """Outer radius of the potential-vortex region r0 [m]: r0/r1 = (1.5 V_max/(Omega r1))^(1/2).

    (Section II-B-1, below eq. II-1.)
    """
    omega = tornado.omega_earth * jnp.sin(jnp.deg2rad(tornado.latitude))
    return tornado.r1 * jnp.sqrt(1.5 * tornado.vmax / (omega * tornado.r1))


def profile_argument(z, tornado: Tornado):
    """p(z) = (z + beta)(1 - exp(-z/alpha)) [m] (eq. II-2): the eddy-viscosity-stretched height."""
    z = jnp.maximum(jnp.asarray(z), 0.0)
    return (z + tornado.beta) * (-jnp.expm1(-z / tornado.alpha))


def azimuthal_profile(z, tornado: Tornado):
    """v_hat(z) = F = 1 - exp(-gamma p(z)) (eq. II-2): swirl relative to the potential vortex."""
    return -jnp.expm1(-gamma(tornado) * profile_argument(z, tornado))


def radial_profile(z, tornado: Tornado):
    """u_hat(z) = -(exp(-gamma p) v_hat)^(1/2) = -(F - F^2)^(1/2) (eq. II-2): radial inflow.

    Negative (toward the axis); |u_hat| = v_hat exactly where F = 1/2.
    """
    s = jnp.exp(-gamma(tornado) * profile_argument(z, tornado))
    return -_safe_sqrt(s * (1.0 - s))


@jax.custom_jvp
def _g_function(s):
    """G(s) = (s - s^2)^(1/2) + 1/2 asin(2s - 1), 0 < s <= 1, whose derivative is sqrt((1-s)/s).

    The integral of (F - F^2)^(1/2) in eq. II-3 is (1/k)[pi/4 - G(exp(-k z))]. The
    custom derivative avoids the 0*inf of the two singular terms at s = 1 (the ground).
    """
    s = jnp.clip(s, 0.0, 1.0)
    return _safe_sqrt(s - s * s) + 0.5 * jnp.arcsin(2.0 * s - 1.0)


@_g_function.defjvp
def _g_function_jvp(primals, tangents):
    (s,), (ds,) = primals, tangents
    s_c = jnp.clip(s, 1e-300, 1.0)
    return _g_function(s), jnp.sqrt((1.0 - s_c) / s_c) * ds


def vertical_profile(z, tornado: Tornado):
    """Vertical-velocity height factor w_tilde(z) (eq. II-3, corrected), dimensionless.

    The full vertical velocity is w = V_max (1/r_bar) dPsi/dr_bar w_tilde(z) (see
    :func:`radial_structure`). With k_L = gamma beta / alpha and G of :func:`_g_function`:

    * z <= alpha:  w_tilde = alpha/(beta gamma r1) [pi/4 - G(exp(-k_L z))]
      (II-3 lower branch; twice this is I-1)
    * z >  alpha:  w_tilde = w_tilde(alpha)
      + [G(exp(-gamma(alpha+beta))) - G(exp(-gamma(z+beta)))]/(gamma r1)

    The low- and high-level approximations p_L = beta z/alpha and p_H = z + beta are
    used *only* here (as in the report); u and v use the exact p(z). w is therefore only
    approximately consistent with continuity (docs/model.md §vertical-velocity;
    tests/test_wind_field.py documents by how much).
    """
    z = jnp.maximum(jnp.asarray(z), 0.0)
    g = gamma(tornado)
    a, b, r1 = tornado.alpha, tornado.beta, tornado.r1
    k_low = g * b / a
    quarter_pi = 0.25 * jnp.pi
    below = z <= a
    z_low = jnp.where(below, z, a)  # (where, not minimum: full derivative at the tie z = alpha)
    w_low = a / (b * g * r1) * (quarter_pi - _g_function(jnp.exp(-k_low * z_low)))
    w_at_alpha = a / (b * g * r1) * (quarter_pi - _g_function(jnp.exp(-k_low * a)))
    z_high = jnp.where(below, a, z)
    w_high = w_at_alpha + (
        _g_function(jnp.exp(-g * (a + b))) - _g_function(jnp.exp(-g * (z_high + b)))
    ) / (g * r1)
    return jnp.where(below, w_low, w_high)


def translation_factor(z, tornado: Tornado):
    """Ground factor on the storm translation, 1 - exp(-beta gamma z / alpha) (Section II-B-1).

    The low-level approximation v_hat(p_L(z)) (the printed exp(+...) is a sign typo; the
    code comment has the minus). It multiplies the whole translation vector (u_tc, v_tc).
    """
    z = jnp.maximum(jnp.asarray(z), 0.0)
    return -jnp.expm1(-tornado.beta * gamma(tornado) * z / tornado.alpha)


def radial_structure(r, tornado: Tornado):
    """Radial factors of eq. II-1 (the code's PSIOR/r_bar and PSIROR) at radius r [m].

    Returns
    -------
    psi_over_r2 : array
        Psi(r_bar)/r_bar^2 with the code's circulation Psi: 1 in the core (r <= r1),
        (r0^2 - r^2)/((r0^2 - 1) r^2) in the potential region (r1 < r <= r0), 0 beyond.
        The horizontal stationary wind is V_max (u_hat, v_hat) * psi_over_r2 * (x, y)/r1
        in the radial/azimuthal directions, which is regular at r = 0.
    dpsi : array
        (1/r_bar) dPsi/dr_bar, the factor on w: 2 in the core, -2/(r0^2 - 1) outside
        the core, 0 beyond r0.
    """
    r = jnp.asarray(r)
    rb = r / tornado.r1
    rb0 = outer_radius(tornado) / tornado.r1
    in_core = rb <= 1.0
    in_potential = (rb > 1.0) & (rb <= rb0)
    rb_safe = jnp.where(in_core, 1.0, rb)
    circulation = (rb0**2 - rb_safe**2) / (rb0**2 - 1.0)
    if tornado.sqrt_psi:
        circulation = _safe_sqrt(circulation)
        dpsi_outer = -1.0 / ((rb0**2 - 1.0) * jnp.where(circulation > 0, circulation, 1.0))
    else:
        dpsi_outer = -2.0 / (rb0**2 - 1.0)
    psi_over_r2 = jnp.where(in_core, 1.0, jnp.where(in_potential, circulation / rb_safe**2, 0.0))
    dpsi = jnp.where(in_core, 2.0, jnp.where(in_potential, dpsi_outer, 0.0))
    return psi_over_r2, dpsi


def stationary_wind(dx, dy, z, tornado: Tornado):
    """Wind of the stationary storm at offset (dx, dy) [m] from its centre, height z [m].

    Eq. II-1 transformed to rectangular components as in Section II-B-1 (the unnumbered
    equations after II-3; code TOTWND): radial V_r = V_max u_hat Psi/r_bar, azimuthal
    V_theta = V_max v_hat Psi/r_bar counter-clockwise (cyclonic), vertical
    w = V_max (1/r_bar)(dPsi/dr_bar) w_tilde(z). Returns an array [..., 3]. [m/s]
    """
    r = _safe_sqrt(dx * dx + dy * dy)
    psi_over_r2, dpsi = radial_structure(r, tornado)
    scale = tornado.vmax * psi_over_r2 / tornado.r1
    u_hat = radial_profile(z, tornado)
    v_hat = azimuthal_profile(z, tornado)
    # V_r u_r + V_theta u_theta with u_r = (dx, dy)/r, u_theta = (-dy, dx)/r.
    vx = scale * (u_hat * dx - v_hat * dy)
    vy = scale * (u_hat * dy + v_hat * dx)
    vz = tornado.vmax * dpsi * vertical_profile(z, tornado)
    return jnp.stack(jnp.broadcast_arrays(vx, vy, vz), axis=-1)


def storm_centre(t, tornado: Tornado):
    """Storm-centre position (x_tc, y_tc) at time t [s]: uniform translation.

    (Not multiplied by the ground factor of the wind's translation term.)
    """
    return tornado.xtc0 + tornado.utc * t, tornado.ytc0 + tornado.vtc * t


def wind_velocity(position, t, tornado: Tornado):
    """Inertial-frame wind vector of the moving storm at ``position`` [m] and time t [s].

    v_w = v_s(stationary, about the moving centre) + (1 - exp(-beta gamma z/alpha)) v_tc
    (Section II-B-1, the unnumbered equations after II-3; docs/model.md §storm-frame,
    §translation-factor). ``position`` has shape
    [..., 3] (x east, y north, z up); the result has the same shape. [m/s]
    Below ground (z < 0) the wind is that at z = 0 (i.e. zero).
    """
    position = jnp.asarray(position)
    x, y, z = position[..., 0], position[..., 1], position[..., 2]
    xc, yc = storm_centre(t, tornado)
    wind = stationary_wind(x - xc, y - yc, z, tornado)
    factor = translation_factor(z, tornado)
    translation = jnp.stack(
        jnp.broadcast_arrays(factor * tornado.utc, factor * tornado.vtc, jnp.zeros_like(factor)),
        axis=-1,
    )
    return wind + translation


def discontinuity_distances(position, t, tornado: Tornado):
    """Signed horizontal distances [m] to the surfaces where the wind is discontinuous.

    The radial factor (1/r) dPsi/dr on w (eq. II-1 as the code computes it, PSIROR) jumps
    from 2 to -2/(r0^2 - 1) at r = r1 and from that to 0 at r = r0, so w, and with it the
    vector field of the trajectory, is discontinuous on the two vertical cylinders
    r = r1 and r = r0 about the moving centre. Returns (r - r1, r - r0) at the
    inertial ``position`` (shape [3]) and time ``t``: negative inside. Used to stop the
    integrator on these surfaces and to apply the jump of the sensitivities there
    (:mod:`tmjax.sensitivity`).
    """
    xc, yc = storm_centre(t, tornado)
    r = _safe_sqrt((position[0] - xc) ** 2 + (position[1] - yc) ** 2)
    return jnp.stack([r - tornado.r1, r - outer_radius(tornado)])


def kink_heights(position, tornado: Tornado):
    """Signed height above z = alpha [m], shape (1,): w switches between the low- and
    high-level forms of eq. II-3 there (continuous, with a jump in slope)."""
    return position[2:3] - tornado.alpha
