"""Equations of motion: the 6-DOF rigid body and the 3-DOF point mass (report II-B-4, IV-C).

Three 6-DOF formulations are provided (docs/model.md §formulations):

``"newton-euler"`` (default, physically consistent)
    The CG translates, m dv_cg/dt = T F_aero + m g; the body rotates about the CG,
    dL_cg/dt = M_aero,O - r_cg x F_aero + M_damp + L x omega with L = I_cg omega. The
    aerodynamic loads are evaluated at the body reference point O (the tables' moment
    centre), whose velocity is v_O = v_cg - T (omega x r_cg).

``"jpl1978"`` (as the report's program computes eqs. II-16 .. II-19)
    The reference point O translates as if it were the CG, m dv_O/dt = T F_aero + m g, and
    rotates with the inertia about O plus a weight moment: dL_O/dt = M_aero,O + M_damp
    - r_cg x (T^T m g) + L x omega, L = I_O omega. The coupling m r_cg x a_O is omitted,
    so this is exact only for r_cg = 0.

    **The sign of the weight moment.** II-19 prints the term as "r_cc . u_3" (sign and
    product garbled). The physical moment of the weight about O is +r_cg x W. Run with
    that sign, the report's CG-offset rows come out mirrored (Table 4-2 runs 4-7: a +10 %
    offset loses 10 % speed where the report loses 4 %, a -10 % offset gains 26 % where the
    report loses 20 %) and the car's regional runs fly 16-28 % too fast horizontally with
    ranges 50-68 % long (car CG 0.95 ft below the centroid). With the opposite sign,
    -r_cg x W, every one of these rows falls within ~10 % in speed (pole runs 4-7: +8, +5,
    +8, +3 %; car runs 1-3: -3, -6, -9 %; run 25: -0.1 %), with no other change. tmjax
    concludes that the 1978 program applied the weight moment with r_cg measured from the
    CG to the reference point (the nomenclature, line 814, says r_cg is measured "from cg of
    missile"), i.e. -r_cg x W, and ``"jpl1978"`` reproduces that. For cylinders this is the
    same as reading the tables' "CG %" with the opposite sign (the inertia about O does not
    depend on the sign). ``"jpl1978-physical"`` keeps the report's structure with the
    physical sign, for comparison (``tmjax validate`` runs all three on the offset rows).

The wind enters only through the :class:`tmjax.wind_field.WindField` interface of the
model's ``tornado`` attribute (any field: the report's :class:`~tmjax.wind_field.Tornado`,
the Rankine vortex, a user field; :mod:`tmjax.fields`): ``velocity(t, x)``,
``discontinuity_distances(t, x)`` and ``kink_distances(t, x)``.

They agree exactly when the CG offset is zero (tested). In all, the relative wind is
taken at the reference point only (eq. II-5; docs/model.md §relative-wind): omega x r
enters through the rate damping of eq. II-9, not through the static coefficients.

State: :class:`RigidBodyState` (position and velocity of the translated point — CG or O —
in inertial axes, the body-to-inertial quaternion, and the angular momentum in body
axes) and :class:`PointMassState`.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .aerodynamics import AeroResult, aero_loads, kink_distances
from .contact import Contact, contact_loads
from .ground_effect import GroundEffect, ground_kink_distances, ground_loads
from .missiles import Body, SphereAero, sphere_drag_coefficient
from .rigid_body import (
    euler_rigid_body,
    matvec,
    quaternion_derivative,
    rotation_matrix,
    solve3,
    transpose_matvec,
)
from .wind_field import WindField

__all__ = [
    "Environment",
    "RigidBodyState",
    "PointMassState",
    "SixDof",
    "ThreeDof",
    "FORMULATIONS",
]

FORMULATIONS = ("newton-euler", "jpl1978", "jpl1978-physical")


class Environment(eqx.Module):
    """Air density [kg/m^3] and gravitational acceleration g [m/s^2] (acting along -z)."""

    density: float
    gravity: float


class RigidBodyState(eqx.Module):
    """6-DOF state (named pytree).

    position : (3,) inertial position of the translated point (CG for "newton-euler",
        body reference point for "jpl1978") [m]
    velocity : (3,) its inertial velocity [m/s]
    quaternion : (4,) body-to-inertial attitude, scalar first (normalised where used)
    angular_momentum : (3,) angular momentum about the translated point, body axes [kg m^2/s]
    """

    position: jnp.ndarray
    velocity: jnp.ndarray
    quaternion: jnp.ndarray
    angular_momentum: jnp.ndarray


class PointMassState(eqx.Module):
    """3-DOF state: position [m] and velocity [m/s] of the point mass, inertial axes."""

    position: jnp.ndarray
    velocity: jnp.ndarray


class Kinematics(eqx.Module):
    """Reference-point kinematics derived from a state (for outputs and the ground event)."""

    position: jnp.ndarray
    velocity: jnp.ndarray


def _at_least_one(distances):
    """Signed distances with a constant +1 appended when there are none: the solver's and
    the sensitivities' event logic then never sees an empty array (a constant distance
    crosses nothing)."""
    return distances if distances.shape[0] else jnp.ones(1)


def sphere_loads(aero: SphereAero, v_rel_body, *, density, area) -> AeroResult:
    """Drag of a sphere along the relative wind, F = (rho/2) |v_rel| v_rel A C_D(Re), no
    moment (the sphere's loads are independent of its attitude and spin; C_D of
    :func:`tmjax.missiles.sphere_drag_coefficient`, Re = rho |v_rel| d / mu)."""
    speed2 = jnp.sum(v_rel_body * v_rel_body)
    moving = speed2 > 0.0
    speed = jnp.where(moving, jnp.sqrt(jnp.where(moving, speed2, 1.0)), 0.0)
    reynolds = density * speed * aero.diameter / aero.viscosity
    cd = sphere_drag_coefficient(reynolds, aero)
    zero = 0.0 * speed
    return AeroResult(
        force=0.5 * density * area * cd * speed * v_rel_body,
        moment=jnp.zeros(3) * speed,
        alpha=zero,
        phi=zero,
        coefficients=jnp.stack([cd, zero, zero, zero, zero, zero]),
        airspeed=speed,
    )


class SixDof(eqx.Module):
    """The 6-DOF trajectory model: wind field + body + environment (eqs. II-5 .. II-19).

    ``tornado`` is any :class:`tmjax.wind_field.WindField` (the name is the report's).
    ``ground``: the missile's :class:`tmjax.ground_effect.GroundEffect` (case column
    ``ground_effect = "on"``), whose increment is added to the free-air loads; ``None``
    (default) leaves the free-air model of the report exactly as it is. ``contact``: the
    ground reaction of a body at rest on the ground (:mod:`tmjax.contact`; used by
    :func:`tmjax.liftoff.liftoff` until lift-off), ``None`` in flight.
    """

    tornado: WindField
    body: Body
    environment: Environment
    formulation: str = eqx.field(static=True, default="newton-euler")
    ground: GroundEffect | None = None
    contact: Contact | None = None

    def __check_init__(self):
        if self.formulation not in FORMULATIONS:
            raise ValueError(f"formulation: {self.formulation!r}; valid: {FORMULATIONS}")

    # -- mass properties of the translated point --------------------------------------
    def inertia(self):
        """Inertia tensor about the translated point (CG or reference point) [kg m^2]."""
        mp = self.body.mass_properties
        return mp.inertia_cg if self.formulation == "newton-euler" else mp.inertia_origin

    def angular_velocity(self, state: RigidBodyState):
        """omega_b = I^-1 L_b (eq. II-10) [rad/s]."""
        return solve3(self.inertia(), state.angular_momentum)

    def reference_point(self, state: RigidBodyState) -> Kinematics:
        """Position and velocity of the body reference point O (inertial)."""
        if self.formulation != "newton-euler":
            return Kinematics(state.position, state.velocity)
        T = rotation_matrix(state.quaternion)
        r_cg = self.body.mass_properties.cg
        omega = self.angular_velocity(state)
        return Kinematics(
            state.position - matvec(T, r_cg), state.velocity - matvec(T, jnp.cross(omega, r_cg))
        )

    def initial_state(self, position_O, velocity_O, quaternion, omega_body) -> RigidBodyState:
        """State from the reference point's position/velocity, attitude and body rates."""
        T = rotation_matrix(quaternion)
        L = matvec(self.inertia(), omega_body)
        if self.formulation != "newton-euler":
            return RigidBodyState(position_O, velocity_O, quaternion, L)
        r_cg = self.body.mass_properties.cg
        return RigidBodyState(
            position_O + matvec(T, r_cg),
            velocity_O + matvec(T, jnp.cross(omega_body, r_cg)),
            quaternion,
            L,
        )

    def discontinuities(self, t, state: RigidBodyState):
        """Signed distances of the reference point to the wind field's discontinuity surfaces."""
        return _at_least_one(
            self.tornado.discontinuity_distances(t, self.reference_point(state).position)
        )

    def kinks(self, t, state: RigidBodyState):
        """Signed distances to where the vector field is continuous but not smooth.

        The wind field's kinks (the report field's profile switch at z = alpha) and the
        coefficient tables' nodes and folds (:func:`tmjax.aerodynamics.kink_distances`;
        none for a sphere); with ``ground`` (case column ``ground_effect = "on"``) also
        the ground model's height and attitude nodes
        (:func:`tmjax.ground_effect.ground_kink_distances`, appended after the free-air
        ones; without ``ground`` the list is exactly the free-air one).
        """
        if isinstance(self.body.aero, SphereAero):
            return _at_least_one(
                self.tornado.kink_distances(t, self.reference_point(state).position)
            )
        T = rotation_matrix(state.quaternion)
        ref = self.reference_point(state)
        wind = self.tornado.velocity(t, ref.position)
        v_rel_body = transpose_matvec(T, wind - ref.velocity)
        parts = [
            self.tornado.kink_distances(t, ref.position),
            kink_distances(self.body.aero, v_rel_body),
        ]
        if self.ground is not None:  # Appendix C ground-plane tables (tmjax.ground_effect)
            parts.append(
                ground_kink_distances(
                    self.ground,
                    T,
                    ref.position,
                    wind - ref.velocity,
                    declared_alpha=self.body.aero.alpha_deg,
                )
            )
        return jnp.concatenate(parts)

    def loads(self, t, state: RigidBodyState):
        """Aerodynamic loads (body axes, about O) and the wind at O: (AeroResult, wind)."""
        T = rotation_matrix(state.quaternion)
        omega = self.angular_velocity(state)
        ref = self.reference_point(state)
        wind = self.tornado.velocity(t, ref.position)
        v_rel_body = transpose_matvec(T, wind - ref.velocity)  # eq. II-5: air relative to the body
        if isinstance(self.body.aero, SphereAero):
            return sphere_loads(
                self.body.aero, v_rel_body, density=self.environment.density, area=self.body.area
            ), wind
        aero = aero_loads(
            self.body.aero,
            v_rel_body,
            omega,
            density=self.environment.density,
            area=self.body.area,
            length=self.body.length,
        )
        if self.ground is not None:  # Appendix C ground-plane tables (tmjax.ground_effect)
            extra = ground_loads(
                self.ground,
                T,
                ref.position,
                wind - ref.velocity,
                density=self.environment.density,
                area=self.body.area,
                length=self.body.length,
            )
            aero = eqx.tree_at(
                lambda a: (a.force, a.moment),
                aero,
                (aero.force + extra.force, aero.moment + extra.moment),
            )
        return aero, wind

    def vector_field(self, t, state: RigidBodyState, args=None) -> RigidBodyState:
        """d(state)/dt (eqs. II-13 .. II-19, dimensional; see the module docstring)."""
        mp = self.body.mass_properties
        T = rotation_matrix(state.quaternion)
        omega = self.angular_velocity(state)
        aero, _ = self.loads(t, state)
        if self.contact is not None:  # ground reaction at the contact points (tmjax.contact)
            ref = self.reference_point(state)
            ground = contact_loads(self.contact, T, ref.position, ref.velocity, omega)
            aero = eqx.tree_at(
                lambda a: (a.force, a.moment),
                aero,
                (aero.force + transpose_matvec(T, ground.force), aero.moment + ground.moment),
            )
        gravity = jnp.array([0.0, 0.0, -self.environment.gravity])
        acceleration = matvec(T, aero.force) / mp.mass + gravity  # eq. II-15, II-16
        if self.formulation == "newton-euler":
            moment = aero.moment - jnp.cross(mp.cg, aero.force)
        else:
            # eq. II-19: weight moment about the reference point (body axes); sign: see the
            # module docstring ("jpl1978" = as the 1978 program computed it).
            sign = 1.0 if self.formulation == "jpl1978-physical" else -1.0
            moment = aero.moment + sign * jnp.cross(mp.cg, transpose_matvec(T, mp.mass * gravity))
        return RigidBodyState(
            position=state.velocity,
            velocity=acceleration,
            quaternion=quaternion_derivative(state.quaternion, omega),
            angular_momentum=euler_rigid_body(state.angular_momentum, omega, moment),
        )


class ThreeDof(eqx.Module):
    """3-DOF point mass with drag only (Section IV-C).

    dv/dt = (rho/2) (C_D A/m) |v_rel| v_rel + g, v_rel = v_wind - v. The flight parameter
    C_D A/m [m^2/kg] is constant along the trajectory (the report's C_D A/W in ft^2/lb is
    the same number per pound mass).
    """

    tornado: WindField
    flight_parameter: float
    environment: Environment

    def reference_point(self, state: PointMassState) -> Kinematics:
        return Kinematics(state.position, state.velocity)

    def discontinuities(self, t, state: PointMassState):
        """Signed distances of the point mass to the wind field's discontinuity surfaces."""
        return _at_least_one(self.tornado.discontinuity_distances(t, state.position))

    def kinks(self, t, state: PointMassState):
        """Signed distances to the wind field's kinks (report field: z = alpha)."""
        return _at_least_one(self.tornado.kink_distances(t, state.position))

    def vector_field(self, t, state: PointMassState, args=None) -> PointMassState:
        wind = self.tornado.velocity(t, state.position)
        v_rel = wind - state.velocity
        speed = jnp.sqrt(jnp.sum(v_rel * v_rel) + 1e-300)
        drag = 0.5 * self.environment.density * self.flight_parameter * speed * v_rel
        gravity = jnp.array([0.0, 0.0, -self.environment.gravity])
        return PointMassState(position=state.velocity, velocity=drag + gravity)
