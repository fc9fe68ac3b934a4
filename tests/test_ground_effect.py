"""Ground-effect coefficients (tmjax.ground_effect; report Appendix C ground-plane tables).

Tiers: *report* (the model reproduces a ground-plane table at its own height and attitude),
*analytic* (free-air limit, mirror symmetry, vertical wind, continuity in height and
attitude, the strip rule against a brute-force sum), and *validation* (bad input is
refused before compute). Everything but the last test is evaluation of the loads (seconds);
``test_forward_sensitivity_with_ground_effect`` runs tmjax.sensitivity and simulate (one
compile each, minutes).
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tmjax.aero_tables import load_table
from tmjax.aerodynamics import aero_loads
from tmjax.api import build_model
from tmjax.cases import GROUP_FIELDS, NUMERIC_FIELDS, CaseError, normalise_cases
from tmjax.ground_effect import (
    COEFFICIENTS,
    HEIGHT_RULES,
    GroundEffectError,
    ground_loads,
    ground_model,
    height_weight,
    increment_coefficients,
    section_clearance,
)
from tmjax.missiles import make_body
from tmjax.rigid_body import quaternion_from_euler, rotation_matrix
from tmjax.sensitivity import finite_differences, sensitivity

RHO = 1.2
SPEED = 50.0
MISSILES = [
    ("pipe12", None),
    ("pipe12", "subcritical"),
    ("rod", None),
    ("plank", None),
    ("car", None),
]
#: compiled once per array shape (eager JAX dispatch is slow here)
_increment = jax.jit(jax.vmap(increment_coefficients, in_axes=(None, None, None, 0)))
_weights = jax.jit(jax.vmap(height_weight, in_axes=(None, 0)))
_ground_loads = eqx.filter_jit(ground_loads)


@functools.cache
def _tunnel_program(key, regime, roll):
    """Compiled (psi (n,), clearance) -> loads for one missile and roll (see below)."""
    body = make_body(key, regime=regime)
    ge = ground_model(key, regime)
    qa = 0.5 * RHO * SPEED**2 * body.area

    @jax.jit
    def run(psis, clearance_units):
        def one(psi):
            # nose into a wind toward +x: nose at -x (yaw 180), +psi turns it toward +y = Y
            q = quaternion_from_euler(180.0 + psi, jnp.asarray(0.0), jnp.asarray(roll))
            T = rotation_matrix(q)
            lowest = (
                jnp.sum(jnp.abs(T[2]) * ge.half_extent) if ge.shape == "box" else ge.half_extent[1]
            )
            pos = jnp.stack([0.0, 0.0, clearance_units * ge.scale + lowest])
            v_rel = jnp.array([SPEED, 0.0, 0.0])
            free = aero_loads(
                body.aero,
                T.T @ v_rel,
                jnp.zeros(3),
                density=RHO,
                area=body.area,
                length=body.length,
            )
            extra = ground_loads(ge, T, pos, v_rel, density=RHO, area=body.area, length=body.length)
            return (
                T @ (free.force + extra.force) / qa,
                T @ (free.moment + extra.moment) / (qa * body.length),
                extra.height,
                T[:, 0],
            )

        return jax.vmap(one)(psis)

    return run


def _tunnel_frame_loads(key, regime, psi_deg, clearance_units, roll=0.0):
    """Free-air + ground loads of ``key`` with its axis horizontal, the wind horizontal along
    +x, the nose into the wind yawed right by psi (array, deg), and the lowest point
    ``clearance_units`` (in the series' scale) above the ground; returns (F/(qA) in inertial
    X, Y, Z (n, 3); M/(qAL) (n, 3); h (n,))."""
    out = _tunnel_program(key, regime, roll)(
        jnp.asarray(psi_deg, dtype=float), jnp.asarray(clearance_units)
    )
    force, moment, h, axis = (np.asarray(a) for a in out)
    a = np.deg2rad(np.asarray(psi_deg, dtype=float))
    np.testing.assert_allclose(axis[:, :2], np.stack([-np.cos(a), np.sin(a)], -1), atol=1e-12)
    return force, moment, h


@pytest.mark.parametrize("table, height", [("C-13", 0.07), ("C-12", 0.29), ("C-11", 0.74)])
def test_pipe_reproduces_ground_table(table, height):
    """Report tier: at the table's h/d, the pipe's drag, side force and yawing moment
    (tunnel axes) are the ground-plane table's, to rounding (C-10 free air + increment)."""
    t = load_table(table)
    force, moment, h = _tunnel_frame_loads("pipe12", None, t.alpha_deg, height)
    np.testing.assert_allclose(h, height, atol=1e-9)
    np.testing.assert_allclose(force[:, 0], t.column("CD")[0], atol=1e-9)  # drag along X
    np.testing.assert_allclose(force[:, 1], t.column("CS")[0], atol=1e-9)  # side force along Y
    np.testing.assert_allclose(-moment[:, 2], t.column("Cn")[0], atol=1e-9)  # nose right = -Z


def test_plank_and_car_reproduce_ground_tables():
    """Report tier: plank C-24 (on edge, 0.083 widths: tunnel roll 90 = model roll 0) and the
    car's lift change C-29 - C-28 at clearance 0 (wheels on the ground)."""
    t = load_table("C-24")
    # roll 90 in floating point leaves the width axis 1e-16 off vertical; arcsin there moves
    # the roll by ~1e-6 deg: tolerance 1e-7
    force, _, h = _tunnel_frame_loads("plank", None, t.alpha_deg, 0.083, roll=90.0)
    np.testing.assert_allclose(h, 0.083, atol=1e-9)
    np.testing.assert_allclose(force[:, 0], t.column("CD")[0], atol=1e-7)
    np.testing.assert_allclose(force[:, 1], t.column("CS")[0], atol=1e-7)
    np.testing.assert_allclose(force[:, 2], t.column("CL")[0], atol=1e-7)  # C-17 prints no C_L
    ground, free = load_table("C-29"), load_table("C-28")
    force, _, h = _tunnel_frame_loads("car", None, ground.alpha_deg, 0.0)
    np.testing.assert_allclose(h, 0.0, atol=1e-9)
    # the free-air car model has no out-of-plane lift (report L1462): the total is the change
    np.testing.assert_allclose(
        force[:, 2], ground.column("CL")[0] - free.column("CL")[0], atol=1e-9
    )


@pytest.mark.parametrize("key, regime", MISSILES)
def test_continuity_in_height(key, regime):
    """Analytic: Delta C(h) is Lipschitz-continuous (no jump at any measured height or at
    h_top), its slope vanishes at h_free (smoothstep), and at and above h_free = 2.98 it is
    exactly zero (the free-air limit). One compiled evaluation per missile."""
    ge = ground_model(key, regime)
    hf = ge.free_air_height
    dense = np.linspace(0.0, 3.5, 3501)  # dh = 1e-3
    extra = np.array([hf - 1e-4, hf, hf + 1e-6, 10.0, 1e6])
    c = np.asarray(_increment(ge, 63.0, 30.0, jnp.asarray(np.concatenate([dense, extra]))))
    c, (near, *above) = c[: dense.size], c[dense.size :]
    steps = np.abs(np.diff(c, axis=0))
    gaps = np.diff(np.asarray(ge.heights)) if len(ge.heights) > 1 else np.array([1.0])
    bound = np.abs(np.asarray(ge.increments)).max() / max(gaps.min(), 1e-3) * 1e-3
    assert steps.max() <= 1.5 * bound + 1e-12
    assert np.abs(near).max() < 1e-6  # zero slope at h_free: O(dh^2) there
    assert np.all(np.asarray(above) == 0.0)
    w = np.asarray(_weights(ge, jnp.asarray(dense)))
    assert np.all(w >= -1e-15) and np.all(w.sum(axis=1) <= 1.0 + 1e-12)


def test_mirror_and_vertical_wind():
    """Analytic: yawing the plank left instead of right mirrors the increment in the wind's
    vertical plane (F_y, M_x, M_z change sign); a vertical relative wind gives none."""
    ge = ground_model("plank")
    body = make_body("plank")
    out = []
    for yaw in (180.0 + 40.0, 180.0 - 40.0):
        T = rotation_matrix(
            quaternion_from_euler(jnp.asarray(yaw), jnp.asarray(0.0), jnp.asarray(0.0))
        )
        g = _ground_loads(
            ge,
            T,
            jnp.array([0.0, 0.0, 0.3]),
            jnp.array([30.0, 0.0, 0.0]),
            density=RHO,
            area=body.area,
            length=body.length,
        )
        out.append((np.asarray(T @ g.force), np.asarray(T @ g.moment)))
    (f1, m1), (f2, m2) = out
    assert np.abs(f1[1]) > 1e-3
    np.testing.assert_allclose(f2, f1 * np.array([1, -1, 1]), atol=1e-9)
    np.testing.assert_allclose(m2, m1 * np.array([-1, 1, -1]), atol=1e-9)
    T = rotation_matrix(
        quaternion_from_euler(jnp.asarray(200.0), jnp.asarray(0.0), jnp.asarray(0.0))
    )
    g = _ground_loads(
        ge,
        T,
        jnp.array([0.0, 0.0, 0.3]),
        jnp.array([0.0, 0.0, -30.0]),
        density=RHO,
        area=body.area,
        length=body.length,
    )
    assert np.abs(np.asarray(g.force)).max() == 0.0 and np.abs(np.asarray(g.moment)).max() == 0.0


@eqx.filter_jit
def _vector_field(model, y):
    return model.vector_field(0.0, y)


def _model(case):
    frame = normalise_cases(case)
    row = frame.iloc[0]
    group = {k: row[k] for k in GROUP_FIELDS}
    group["dof"] = int(group["dof"])
    group["default_mass"] = True
    params = {k: jnp.asarray(float(row[k])) for k in NUMERIC_FIELDS}
    return build_model(params, group)


def test_off_and_high_are_today_model():
    """Free-air limit through the engine's model: with ground_effect on, at 10 m (h/d 30) the
    vector field equals today's bit for bit; near the ground it differs."""
    base = dict(missile="pipe12", yaw=70.0, pitch=5.0, u0=0.0, w0=0.0)
    for z0, equal in ((10.0, True), (0.3, False)):
        (m_off, y_off), (m_on, y_on) = (
            _model({**base, "z0": z0, "ground_effect": g}) for g in ("off", "on")
        )
        assert m_off.ground is None and m_on.ground is not None
        d_off = _vector_field(m_off, y_off)
        d_on = _vector_field(m_on, y_on)
        same = all(
            bool(jnp.all(a == b))
            for a, b in zip(jax.tree.leaves(d_off), jax.tree.leaves(d_on), strict=True)
        )
        assert same == equal


def test_bad_input_is_refused():
    with pytest.raises(CaseError, match="ground_effect.*valid"):
        normalise_cases({"ground_effect": "yes"})
    with pytest.raises(CaseError, match="ground_effect.*rg176_sphere"):
        normalise_cases({"missile": "rg176_sphere", "ground_effect": "on"})
    with pytest.raises(CaseError, match="ground_effect.*dof = 6"):
        normalise_cases({"dof": 3, "flight_parameter": 0.01, "ground_effect": "on"})


def test_coefficient_order_and_tables():
    assert COEFFICIENTS == ("CD", "CS", "CL", "Croll", "Cm", "Cn")
    assert {"C-11", "C-12", "C-13", "C-4", "C-5"} <= set(ground_model("pipe12").tables)
    assert "C-7" in ground_model("rod").tables


# -- tilted bodies: the height rules (docs/ground_effect.md "h") -----------------------

_WIND = np.array([40.0, 5.0, -3.0])


@functools.cache
def _attitude_program(key, rule):
    """Compiled (yaw, pitch, roll [deg], z_O [m]) -> (F, M) of the increment, inertial."""
    ge = ground_model(key, None, rule)
    body = make_body(key)

    @jax.jit
    def run(yaw, pitch, roll, z):
        T = rotation_matrix(quaternion_from_euler(yaw, pitch, roll))
        g = ground_loads(
            ge,
            T,
            jnp.stack([0.0, 0.0, z]),
            jnp.asarray(_WIND),
            density=RHO,
            area=body.area,
            length=body.length,
        )
        return T @ g.force, T @ g.moment

    return run


def _loads(key, rule, yaw, pitch, roll, z):
    f, m = _attitude_program(key, rule)(*(jnp.asarray(float(a)) for a in (yaw, pitch, roll, z)))
    return np.asarray(f), np.asarray(m)


@pytest.mark.parametrize("key", ["pipe12", "plank", "car"])
def test_strip_rule_is_the_mean_over_the_cross_sections(key):
    """Analytic: with height_rule strip the increment is the average over the length of the
    increment at each cross-section's own clearance, and its moment includes the moment of
    that distribution about the mid-length (b1 x first moment): checked against a brute-force
    trapezoid sum over 4001 stations (the exact piecewise Gauss integral differs from it by
    the trapezoid's own error, < 1e-4 of the force). Parallel to the ground the three rules
    are the same (the tables' own definition); tilted they differ."""
    ge = ground_model(key, None, "strip")
    body = make_body(key)
    ts = np.linspace(-0.5, 0.5, 4001)
    per_station = jax.jit(jax.vmap(increment_coefficients, in_axes=(None, None, None, 0)))
    for yaw, pitch, roll, z in ((200.0, 20.0, 10.0, 1.0), (230.0, -45.0, 30.0, 2.5)):
        T = rotation_matrix(quaternion_from_euler(*(jnp.asarray(a) for a in (yaw, pitch, roll))))
        h_mid, span = (float(a) for a in section_clearance(ge, jnp.array([0.0, 0.0, z]), T))
        T = np.asarray(T)
        X = _WIND / np.linalg.norm(_WIND)
        Z = np.array([0.0, 0.0, 1.0]) - X[2] * X
        Z /= np.linalg.norm(Z)
        Y = np.cross(Z, X)
        b1 = T[:, 0]
        c = b1 @ X
        psi = np.rad2deg(np.arctan2(np.sqrt(1.0 - c * c), abs(c)))
        phi = 90.0 - np.rad2deg(np.arcsin(abs(T[2, 1])))
        up = (-1.0 if c > 0 else 1.0) * b1
        s = (up @ Y) / np.hypot(up @ Y, up @ Z)  # mirror factor of the odd increments
        dc = np.asarray(per_station(ge, psi, phi, jnp.asarray((h_mid + span * ts) / ge.scale)))
        mean = np.trapezoid(dc, ts, axis=0)
        first = np.trapezoid(dc * ts[:, None], ts, axis=0)
        qa = 0.5 * RHO * (_WIND @ _WIND) * (1.0 - X[2] ** 2) * body.area
        force = qa * (mean[0] * X + s * mean[1] * Y + mean[2] * Z)
        moment = qa * body.length * (-s * mean[3] * X + mean[4] * Y - s * mean[5] * Z)
        moment += (
            qa
            * 2.0
            * ge.half_extent[0]
            * np.cross(b1, first[0] * X + s * first[1] * Y + first[2] * Z)
        )
        f, m = _loads(key, "strip", yaw, pitch, roll, z)
        scale = max(np.abs(force).max(), 1e-3 * qa)
        np.testing.assert_allclose(f, force, atol=1e-4 * scale)
        np.testing.assert_allclose(m, moment, atol=1e-4 * scale * body.length)
    level = [_loads(key, r, 200.0, 0.0, 0.0, 0.3) for r in HEIGHT_RULES]
    for f, m in level[1:]:
        np.testing.assert_allclose(f, level[0][0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(m, level[0][1], rtol=1e-12, atol=1e-12)
    tilted = [_loads(key, r, 200.0, 20.0, 0.0, 1.0)[0] for r in HEIGHT_RULES]
    assert np.abs(tilted[0] - tilted[2]).max() > 1e-3 * np.abs(tilted[2]).max()


def test_strip_rule_is_smooth_through_level():
    """Analytic: the strip average switches to its two-term series for spans below 1e-6
    heights; through pitch 0 the loads and their forward derivative (jacfwd) are continuous
    and the derivative matches a central difference (step 1e-4 deg) to 1e-4 relative."""
    ge = ground_model("pipe12", None, "strip")
    body = make_body("pipe12")

    def loads(pitch):
        T = rotation_matrix(quaternion_from_euler(jnp.asarray(200.0), pitch, jnp.asarray(0.0)))
        g = ground_loads(
            ge,
            T,
            jnp.array([0.0, 0.0, 0.25]),
            jnp.asarray(_WIND),
            density=RHO,
            area=body.area,
            length=body.length,
        )
        return jnp.concatenate([g.force, g.moment])

    f, jac = jax.jit(loads), jax.jit(jax.jacfwd(loads))
    values = np.stack([np.asarray(f(jnp.asarray(p))) for p in (-1e-9, 0.0, 1e-9)])
    np.testing.assert_allclose(
        values, np.broadcast_to(values[1], values.shape), rtol=1e-6, atol=1e-9
    )
    for p in (0.0, 1e-7, 1.0):
        d = np.asarray(jac(jnp.asarray(p)))
        e = 1e-4
        fd = (np.asarray(f(jnp.asarray(p + e))) - np.asarray(f(jnp.asarray(p - e)))) / (2 * e)
        assert np.all(np.isfinite(d))
        np.testing.assert_allclose(d, fd, rtol=1e-4, atol=1e-4 * np.abs(fd).max())


def test_height_rule_is_checked():
    assert HEIGHT_RULES == ("strip", "mid", "lowest")
    assert ground_model("pipe12").height_rule == "strip"  # the data file's default
    with pytest.raises(GroundEffectError, match="height_rule.*strip, mid, lowest"):
        ground_model("pipe12", None, "bottom")


@pytest.mark.parametrize("key", ["pipe12", "plank"])
def test_pitched_body_crossing_the_wind_plane_is_continuous(key):
    """Analytic: a body pitched 30 deg nose up into a horizontal wind, its axis in the
    wind's vertical plane (yaw 180), is its own mirror image: the side force and the
    rolling and yawing moments of the increment vanish, and yawing it by +-1e-6 deg
    changes the loads by O(1e-6) (the mirror-odd increments scale with the horizontal
    share of the cross-flow, not with its sign)."""
    wind = np.array([40.0, 0.0, 0.0])
    ge = ground_model(key)
    body = make_body(key)

    @jax.jit
    def loads(yaw):
        T = rotation_matrix(quaternion_from_euler(yaw, jnp.asarray(30.0), jnp.asarray(0.0)))
        g = ground_loads(
            ge,
            T,
            jnp.array([0.0, 0.0, 0.8]),
            jnp.asarray(wind),
            density=RHO,
            area=body.area,
            length=body.length,
        )
        return jnp.concatenate([T @ g.force, T @ g.moment])

    mid = np.asarray(loads(jnp.asarray(180.0)))
    scale = np.abs(mid).max()
    assert scale > 1.0  # the ground acts here
    np.testing.assert_allclose(mid[[1, 3, 5]], 0.0, atol=1e-9 * scale)
    for e in (1e-6, -1e-6):
        side = np.asarray(loads(jnp.asarray(180.0 + e)))
        np.testing.assert_allclose(side, mid, atol=1e-4 * scale)


#: Table 4-3 run 1 ("aero, pile": the 12-in pipe released at rest 6 ft up, pitched 45 deg
#: nose up into the wind, lower end at h/d 0.3), SI, with ground effect on.
PILE = dict(
    missile="pipe12",
    regime="supercritical",
    formulation="jpl1978",
    nu0=0.0929030,
    alpha=1.0668,
    beta=82.296,
    z0=1.8288,
    u0=0.0,
    w0=0.0,
    pitch=45.0,
    yaw=180.0,
    vmax=100.584,
    utc=13.4112,
    vtc=0.0,
    r1=160.9344,
    xtc0=0.0,
    ytc0=160.7734656,
    ground_effect="on",
)


@pytest.mark.slow
def test_forward_sensitivity_with_ground_effect():
    """Analytic: d range / d pitch of the pile run with ground effect on, forward
    sensitivities (tmjax.sensitivity, default rtol 1e-10, tangent tolerance 1e-7) against
    Richardson-extrapolated central differences of simulate at rtol 1e-12
    (tmjax.sensitivity.finite_differences, steps 1e-3 and 1e-4 x 45 deg).

    Tolerance 1e-4 relative: the target of tests/test_sensitivity.py for smooth outputs
    (the forward sensitivities carry ~1e-5, the differences ~1e-6 at these steps).
    Measured 1.0e-5 (range 9.631 m, 1.469e-3 m/deg). Range is smooth here: one impact, far
    from grazing (derivative_status ok). With the first version's sign mirror factor (a jump
    of the side force as the pitched pipe's axis crossed the wind's vertical plane) the same
    comparison was 3.2e-2 off; with ground effect off 9.9e-6."""
    ad = sensitivity([PILE], outputs=("range",), wrt=("pitch",), progress=False)
    fd = finite_differences([PILE], outputs=("range",), wrt=("pitch",))
    assert ad["status"].iloc[0] == "ok" and ad["derivative_status"].iloc[0] == "ok"
    assert fd["status"].iloc[0] == "ok"
    a, f = float(ad["d_range_d_pitch"].iloc[0]), float(fd["d_range_d_pitch"].iloc[0])
    assert abs(f) > 1e-4  # a derivative worth comparing (m/deg)
    assert abs(a - f) <= 1e-4 * abs(f)


# -- kinks of the ground model declared to the solver (docs/ground_effect.md §4) --------


def test_kinks_without_ground_effect_are_the_free_air_ones():
    """With ground_effect off SixDof.kinks is, bit for bit, the wind field's kinks followed
    by the free-air tables' (the list the solver had before the ground model's kinks were
    declared: same values, same order, same length, so the same steps); with it on, that
    list is the prefix and the ground model's distances follow."""
    from tmjax.aerodynamics import kink_distances
    from tmjax.rigid_body import transpose_matvec

    for key in ("pipe12", "plank", "car"):
        case = dict(missile=key, z0=0.5, pitch=5.0, yaw=30.0, roll=10.0, u0=3.0, w0=-1.0)
        (m_off, y), (m_on, _) = (_model({**case, "ground_effect": g}) for g in ("off", "on"))
        T = rotation_matrix(y.quaternion)
        ref = m_off.reference_point(y)
        wind = m_off.tornado.velocity(0.0, ref.position)
        expected = np.concatenate(
            [
                np.asarray(m_off.tornado.kink_distances(0.0, ref.position)),
                np.asarray(
                    kink_distances(m_off.body.aero, transpose_matvec(T, wind - ref.velocity))
                ),
            ]
        )
        off, on = np.asarray(m_off.kinks(0.0, y)), np.asarray(m_on.kinks(0.0, y))
        assert off.shape == expected.shape and np.array_equal(off, expected)
        assert on.shape[0] > off.shape[0] and np.array_equal(on[: off.shape[0]], off)


@functools.cache
def _height_scan(key, rule, yaw, pitch, roll):
    """Compiled z_O (n,) -> (increment F/(qA) inertial (n, 3), ground kink distances (n, s))
    for one attitude in the horizontal wind _WIND."""
    from tmjax.ground_effect import ground_kink_distances

    ge = ground_model(key, None, rule)
    body = make_body(key)
    qa = 0.5 * RHO * float(_WIND @ _WIND) * body.area
    T = rotation_matrix(quaternion_from_euler(*(jnp.asarray(float(a)) for a in (yaw, pitch, roll))))
    wind = jnp.asarray(_WIND * np.array([1.0, 1.0, 0.0]))

    @jax.jit
    def run(zs):
        def one(z):
            pos = jnp.stack([0.0, 0.0, z])
            g = ground_loads(ge, T, pos, wind, density=RHO, area=body.area, length=body.length)
            k = ground_kink_distances(ge, T, pos, wind, declared_alpha=body.aero.alpha_deg)
            return T @ g.force / qa, k

        return jax.vmap(one)(zs)

    return ge, run


def _kinks_cover_slope_jumps(values, distances, spacing, *, jump=2e-2):
    """Every slope jump of ``values`` along an evenly spaced scan (a second difference
    above ``spacing`` x ``jump``: a slope jump gives ``spacing`` x its size; linear
    interpolation gives rounding, the smoothstep in height at most ``spacing``^2 x 6
    |Delta C| / (h_free - h_top)^2 < 3e-6 at spacing 1e-3 heights) lies where a declared
    distance changes sign (at the sample or a neighbour); returns the number found."""
    second = np.abs(values[2:] - 2.0 * values[1:-1] + values[:-2]).max(axis=1)
    jumps = np.nonzero(second > jump * spacing)[0] + 1
    sign = distances > 0.0
    changes = np.any(sign[1:] != sign[:-1], axis=1)  # between sample i and i + 1
    for i in jumps:
        assert changes[i - 1] or changes[i], f"slope jump at sample {i} not declared"
    return jumps.size


@pytest.mark.parametrize(
    "key, rule, attitude",
    [
        ("pipe12", "strip", (200.0, 0.0, 0.0)),
        ("pipe12", "lowest", (200.0, 3.0, 0.0)),
        ("pipe12", "mid", (200.0, 3.0, 0.0)),
        ("plank", "strip", (230.0, 0.0, 40.0)),
        ("car", "strip", (250.0, 0.0, 0.0)),
    ],
)
def test_ground_kinks_are_declared_in_height(key, rule, attitude):
    """Analytic: scanning the height of a body through the ground layer, every slope jump
    of the increment (the measured heights of its series, Tables C-4 .. C-29, and the
    lowest node, where the lowest table starts to hold) lies where one of
    ground_kink_distances changes sign; level bodies with any rule and a tilted one with
    the lowest and mid rules, whose heights are one number per attitude. Above h_free
    no distance changes sign (the gated attitude ones stay positive)."""
    ge, run = _height_scan(key, rule, *attitude)
    dz = 1e-3 * ge.scale
    tilt = ge.half_extent[0] * abs(np.sin(np.deg2rad(attitude[1])))  # mid: the centre's height
    zs = np.arange(0.0, 4.0 * ge.scale, dz) + (0.0 if rule == "mid" else tilt)
    zs = zs + (ge.half_extent[1] if ge.shape == "cylinder" else 0.6 * ge.half_extent[2])
    force, dist = (np.asarray(a) for a in run(jnp.asarray(zs)))
    found = _kinks_cover_slope_jumps(force, dist, dz / ge.scale)
    assert found >= (0 if key == "car" else 2)  # the car's C-29 at h = 0 joins with zero slope
    high = np.asarray(run(jnp.asarray(np.array([3.5, 10.0, 100.0]) * ge.scale + zs[-1]))[1])
    assert np.all(high > 0.0)


def test_ground_kinks_are_declared_in_roll():
    """Analytic: rolling the plank about its long axis 0.1 widths above the ground (psi
    fixed, so the free-air angle nodes do not move) crosses the ground tables' roll
    blocks (phi 30, 60 deg), the fold where the width axis is level and the switches of
    the lowest corner; every slope jump of the increment lies where a ground kink
    distance changes sign."""
    from tmjax.ground_effect import ground_kink_distances

    ge = ground_model("plank")
    body = make_body("plank")
    wind = jnp.asarray(_WIND * np.array([1.0, 1.0, 0.0]))
    qa = 0.5 * RHO * float(_WIND @ _WIND) * body.area

    @jax.jit
    def run(rolls, z):
        def one(roll):
            T = rotation_matrix(quaternion_from_euler(jnp.asarray(230.0), jnp.asarray(0.0), roll))
            low = jnp.sum(jnp.abs(T[2]) * ge.half_extent)
            pos = jnp.stack([0.0, 0.0, z + low])
            g = ground_loads(ge, T, pos, wind, density=RHO, area=body.area, length=body.length)
            k = ground_kink_distances(ge, T, pos, wind, declared_alpha=body.aero.alpha_deg)
            return T @ g.force / qa, k

        return jax.vmap(one)(rolls)

    step = 0.01
    rolls = jnp.asarray(np.arange(-100.0, 100.0, step))
    force, dist = (np.asarray(a) for a in run(rolls, jnp.asarray(0.1 * ge.scale)))
    # slope jumps of (Delta C / 30 deg) x 0.01 deg ~ 3e-5; smooth curvature ~ 1e-8 per step
    found = _kinks_cover_slope_jumps(force, dist, step, jump=2e-4)
    assert found >= 5  # phi 30, 60 on both sides of level, the level fold
    _, high = run(rolls, jnp.asarray(3.0 * ge.scale))  # clear of the layer: nothing crosses
    assert np.all(np.asarray(high) > 0.0)


# -- the height rule as a case column (docs/ground_effect.md "h") ----------------------


def test_height_rule_is_a_case_column():
    """Each rule is selectable per case: the case column ``height_rule`` (default the data
    file's ``strip``) reaches the model built for the row (tmjax.api.build_model through
    the case groups), and a tilted pipe near the ground gets the loads of that rule
    (its ground model is ground_model(..., height_rule=rule), the increment SixDof.loads
    adds; the three differ for a pipe pitched 20 deg 1 m up); with ground effect off it
    has no effect (no ground model)."""
    from tmjax.api import case_groups

    assert normalise_cases({})["height_rule"].iloc[0] == "strip"
    base = dict(missile="pipe12", z0=1.0, yaw=200.0, pitch=20.0, u0=0.0, w0=0.0)
    frame = normalise_cases(
        [{**base, "ground_effect": "on", "height_rule": r} for r in HEIGHT_RULES]
        + [{**base, "ground_effect": "off", "height_rule": "mid"}]
    )
    groups = [(g["height_rule"], g["ground_effect"], list(rows)) for g, rows in case_groups(frame)]
    assert groups == [("strip", "on", [0]), ("mid", "on", [1]), ("lowest", "on", [2])] + [
        ("mid", "off", [3])
    ]
    body = make_body("pipe12")
    forces = []
    for rule in HEIGHT_RULES:
        model, y = _model({**base, "ground_effect": "on", "height_rule": rule})
        assert model.ground.height_rule == rule
        assert model.ground is ground_model("pipe12", None, rule)  # what SixDof.loads adds
        T = rotation_matrix(y.quaternion)
        ref = model.reference_point(y)
        wind = model.tornado.velocity(0.0, ref.position)
        direct = _ground_loads(
            model.ground,
            T,
            ref.position,
            wind - ref.velocity,
            density=model.environment.density,
            area=body.area,
            length=body.length,
        )
        forces.append(np.asarray(direct.force))
    assert np.abs(forces[0] - forces[2]).max() > 1e-2 * np.abs(forces[2]).max()
    assert np.abs(forces[0] - forces[1]).max() > 1e-2 * np.abs(forces[0]).max()
    assert _model({**base, "height_rule": "lowest"})[0].ground is None  # ground effect off


def test_bad_height_rule_is_refused_before_compute(tmp_path, capsys):
    """An invalid height_rule is a CaseError naming the column and the allowed values, from
    the case table (normalise_cases, simulate, liftoff) and from a sweep spec (tmjax sweep
    exits 2 with that message before anything is compiled or written)."""
    import tmjax
    from tmjax.cli import main
    from tmjax.liftoff import check_cases

    match = r"column 'height_rule', row 1: unknown height_rule 'bottom'; valid: \['strip', 'mid'"
    rows = [{"ground_effect": "on"}, {"ground_effect": "on", "height_rule": "bottom"}]
    for run in (normalise_cases, tmjax.simulate, check_cases):
        with pytest.raises(CaseError, match=match):
            run(rows)
    with pytest.raises(CaseError, match="height_rule.*expected a string"):
        normalise_cases({"height_rule": 1.0})
    spec = tmp_path / "bad.toml"
    spec.write_text('[base]\nground_effect = "on"\nheight_rule = "Strip"\n')
    assert main(["sweep", str(spec), "-o", str(tmp_path / "out.parquet")]) == 2
    err = capsys.readouterr().err
    assert "height_rule" in err and "'strip', 'mid', 'lowest'" in err
    assert not (tmp_path / "out.parquet").exists()
