"""tmjax.risk: targets (analytic geometry), scenario validation, and the Monte Carlo engine
against a scenario with a known answer.

Tiers (STYLE.md): *analytic* — signed distances and faces of boxes and cylinders;
*independent reference* — the proof scenario, whose expected hits per strike come from a
dense deterministic quadrature over V_max of hit intervals computed with SciPy's DOP853
(rtol 1e-11), not with tmjax's solver; *self-consistency* — results independent of
chunking, threads and the resumable sweep path.

The proof scenario (docs/risk.md, "Proof"): a steady uniform wind V along +x (the
``uniform`` field: the intensity is the wind speed), point masses (3-DOF) released from
rest at height z0 from a zone rectangle, a box target [20, 30] x [-5, 5] x [0, 8] m. A
point mass released at p moves in the x-z plane along p + (X(t), 0, Z(t)), the same curve
for every p (the wind is uniform), so it hits the box iff p_y lies in [-5, 5] and p_x lies
in [20 - X_g, 30 - X_H] (X_H: drift when it descends through the roof height, X_g: at the
ground); through the roof iff p_x + X_H >= 20, else through the west face. The
probability is the overlap of that interval with the zone, exactly.

One compiled program serves every test but the at-rest ones (3-DOF pipe12 in the uniform
field, vector width 8, the same settings); those add three (the plank's on-ground program of
tmjax.liftoff, its 6-DOF target flight, and tmjax.simulate's 6-DOF flight for the
cross-check against tmjax.liftoff).
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from tmjax.cli import main
from tmjax.constants import G0, RHO_AIR_REPORT
from tmjax.risk import layout_from_dict
from tmjax.risk.montecarlo import estimate, run_risk
from tmjax.risk.scenario import (
    ScenarioError,
    case_columns,
    load_scenario,
    sample_stratum,
    scenario_from_dict,
)
from tmjax.risk.targets import TargetError
from tmjax.risk.targets import clearance as _clearance
from tmjax.risk.targets import impact_record as _impact_record
from tmjax.risk.targets import target_distances as _target_distances

# jitted (one small program each instead of dozens of eager op compilations)
target_distances = jax.jit(_target_distances, static_argnums=0)
clearance = jax.jit(_clearance, static_argnums=0)


def impact_record(layout, x, v, axis=None, mass=None):
    return jax.jit(_impact_record, static_argnums=0)(layout, x, v, axis, mass)


BOX = {"name": "box", "centre": ["25 m", "0 m"], "size": ["10 m", "10 m", "8 m"]}
ZONES = {  # zone: x range, y range, release height, flight parameter [m^2/kg], count
    "A": ((-40.0, 10.0), (-10.0, 10.0), 25.0, 0.05, 3),
    "B": ((-20.0, 15.0), (-20.0, 0.0), 12.0, 0.03, 1),
}
INTENSITY = ((20.0, 30.0, 45.0), (1.0, 0.4, 0.0))  # V nodes [m/s], exceedance
#: release rule: an object is released iff the track passes within k r1 = 2000 m of it; the
#: offset d is uniform in [-W, W] = [-2100, 2100] m and every |p_y| <= 100 m, so the
#: probability of a release per strike is exactly 2 k r1 / 2W for every object
RELEASED = 4000.0 / 4200.0
PROOF_FILE = Path(__file__).resolve().parents[1] / "sweeps" / "risk" / "proof.toml"


def proof_raw(
    samples=512, rounds=2, allocation="proportional", seed=7, offset_sampling=None
) -> dict:
    mc = {} if offset_sampling is None else {"offset_sampling": offset_sampling}
    return {
        "name": "proof",
        "seed": seed,
        "hazard": {
            "occurrence_rate": "1e-4 /km^2/yr",
            "path_length": "10 km",
            "offset_half_width": "2100 m",
            "wind_field": "uniform",
            "r1": "2000 m",
            "heading": "0 deg",
            "intensity": {
                "vmax": [f"{v} m/s" for v in INTENSITY[0]],
                "exceedance": list(INTENSITY[1]),
            },
        },
        "inventory": [
            {
                "zone": z,
                "missile": "pipe12",
                "count": n,
                "x": [f"{x[0]} m", f"{x[1]} m"],
                "y": [f"{y[0]} m", f"{y[1]} m"],
                "case": {"dof": 3, "flight_parameter": fp},
                "release": {"z0": f"{z0} m"},
            }
            for z, (x, y, z0, fp, n) in ZONES.items()
        ],
        "targets": {"box": [BOX]},
        "solver": {"vector_width": 8},
        "montecarlo": {
            "samples_per_round": samples,
            "max_rounds": rounds,
            "rel_error": 1e-3,
            "allocation": allocation,
            **mc,
        },
    }


# -- the independent reference ----------------------------------------------------------------
def _drift(V, fp, z0, H=8.0):
    """(X_H, X_g, velocity at the roof height, velocity at the ground) by SciPy DOP853."""

    def f(t, y):
        rx, rz = V - y[2], -y[3]
        k = 0.5 * RHO_AIR_REPORT * fp * math.hypot(rx, rz)
        return [y[2], y[3], k * rx, k * rz - G0]

    at_roof = lambda t, y: y[1] - H  # noqa: E731
    at_ground = lambda t, y: y[1]  # noqa: E731
    at_ground.terminal = True
    sol = solve_ivp(
        f,
        (0, 60),
        [0.0, z0, 0.0, 0.0],
        events=[at_roof, at_ground],
        rtol=1e-11,
        atol=1e-11,
        method="DOP853",
    )
    roof, ground = sol.y_events[0][0], sol.y_events[1][0]
    return roof[0], ground[0], roof[2:], ground[2:]


@pytest.fixture(scope="module")
def reference():
    """Per zone: spline interpolants of X_H(V) and X_g(V) over the table's V range."""
    vs = np.linspace(INTENSITY[0][0], INTENSITY[0][-1], 101)
    out = {}
    for z, (_, _, z0, fp, _) in ZONES.items():
        d = np.array([_drift(v, fp, z0)[:2] for v in vs])
        out[z] = (CubicSpline(vs, d[:, 0]), CubicSpline(vs, d[:, 1]))
    return out


def _exact_hits_per_strike(reference) -> float:
    """P(release) sum_i P_i sum_e N_e (1/dV) int P(hit | V, e) dV by composite Simpson (4001
    nodes per class, :func:`_hit_probabilities`): P(hit | V) = |[20 - X_g, 30 - X_H] n
    zone_x| / |zone_x| x |[-5, 5] n zone_y| / |zone_y|, P(release) = :data:`RELEASED`."""
    v, e = INTENSITY
    weights = [(e[i] - e[i + 1]) * zone[4] for i in range(len(v) - 1) for zone in ZONES.values()]
    return RELEASED * float(np.dot(weights, _hit_probabilities(reference)))


def _predicted(samples, reference) -> np.ndarray:
    """Reference verdict per sample: 0 roof, 1 west face, -1 ground."""
    out = np.full(len(samples), -1)
    for z, (_, _, z0, _, _) in ZONES.items():
        sel = (samples["z0"] == z0).to_numpy()
        V = samples.loc[sel, "vmax"].to_numpy()
        px, py = samples.loc[sel, "site_x"].to_numpy(), samples.loc[sel, "site_y"].to_numpy()
        xh, xg = reference[z][0](V), reference[z][1](V)
        in_y = np.abs(py) <= 5.0
        roof = in_y & (px + xh >= 20) & (px + xh <= 30)
        west = in_y & (px + xh < 20) & (px + xg >= 20)
        out[sel] = np.where(roof, 0, np.where(west, 1, -1))
    return out


@pytest.fixture(scope="module")
def proof():
    return run_risk(scenario_from_dict(proof_raw()), progress=False)


# -- analytic: targets -------------------------------------------------------------------------
def test_box_and_cylinder_distances_and_faces():
    layout = layout_from_dict(
        {
            "box": [{**BOX, "rotation": "90 deg"}],
            "cylinder": [
                {"name": "tank", "centre": ["0 m", "50 m"], "radius": "5 m", "height": "10 m"}
            ],
        }
    )
    x = lambda *p: np.asarray(p, dtype=float)  # noqa: E731
    # rotated 90 deg the 10 x 10 box is the same footprint; outside a corner: Euclidean
    d = np.asarray(target_distances(layout, x(33.0, 9.0, 4.0)))
    assert d[0] == pytest.approx(5.0)  # (3, 4) from the edge at (30, 5)
    assert d[1] == pytest.approx(math.hypot(33, 41) - 5.0)
    assert float(target_distances(layout, x(25.0, 0.0, 4.0))[0]) == pytest.approx(-4.0)  # inside
    assert float(target_distances(layout, x(0.0, 50.0, 13.0))[1]) == pytest.approx(
        3.0
    )  # over the roof
    assert float(clearance(layout, x(-100.0, 0.0, 2.0))) == pytest.approx(2.0)  # the ground
    rec = impact_record(
        layout, x(20.0, 1.0, 3.0), x(10.0, 0.0, -10.0), axis=x(1.0, 0.0, 0.0), mass=2.0
    )
    assert int(rec["target"]) == 0
    # rotation 90 deg: local +x' is north and +y' west; labels follow the outward normal
    assert layout.targets[0].faces[int(rec["face"])][0] == "py"
    assert layout.face_label(0, int(rec["face"])) == "west"
    assert float(rec["normal_speed"]) == pytest.approx(10.0)
    assert float(rec["tangential_speed"]) == pytest.approx(10.0)
    assert float(rec["impact_angle"]) == pytest.approx(45.0)
    assert float(rec["axis_angle"]) == pytest.approx(0.0)  # end-on
    assert float(rec["kinetic_energy"]) == pytest.approx(200.0)
    wall = impact_record(
        layout, x(0.0, 45.0, 5.0), x(0.0, 7.0, 0.0), axis=x(0.0, 0.0, 1.0), mass=1.0
    )
    assert (int(wall["target"]), layout.face_label(1, int(wall["face"]))) == (1, "wall")
    assert float(wall["axis_angle"]) == pytest.approx(90.0)  # side-on
    roof = impact_record(layout, x(1.0, 50.0, 10.0), x(3.0, 0.0, -4.0))
    assert layout.face_label(1, int(roof["face"])) == "roof"
    assert float(roof["normal_speed"]) == pytest.approx(4.0)


@pytest.mark.parametrize(
    "raw, message",
    [
        (
            {"box": [{"name": "a", "centre": ["0 m", "0 m"], "size": ["1 m", "2 m", "-3 m"]}]},
            r"size\[2\].*outside the allowed range \(0, 10000\] m",
        ),
        (
            {"box": [{"name": "a", "centre": ["0 m"], "size": ["1 m", "2 m", "3 m"]}]},
            r"centre: expected \[x, y\]",
        ),
        (
            {"cylinder": [{"name": "t", "centre": ["0 m", "0 m"], "radius": "2 m"}]},
            "missing key 'height'",
        ),
        (
            {
                "box": [
                    {
                        "name": "a",
                        "centre": ["0 m", "0 m"],
                        "size": ["1 m", "2 m", "3 m"],
                        "faces": {"top": "x"},
                    }
                ]
            },
            r"unknown face\(s\) \['top'\]",
        ),
        (
            {"box": [{"name": "a", "centre": ["0 m", "0 m"], "size": ["1 m", "1 m", "1 m"]}] * 2},
            "duplicate",
        ),
    ],
)
def test_layout_errors_name_the_key(raw, message):
    with pytest.raises(TargetError, match=message):
        layout_from_dict(raw)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda r: r["hazard"].update(occurrence_rate="5 /km^2/yr"), "outside the allowed range"),
        (
            lambda r: r["hazard"].update(offset_half_width="100 m"),
            "does not cover inventory zone 'A'",
        ),
        (lambda r: r["hazard"]["intensity"].update(exceedance=[1.0, 0.5, 0.6]), "never increase"),
        (
            lambda r: r["hazard"].update(r1="5 m"),
            r"hazard.r1.*outside the allowed range \[10, 2000\] m",
        ),
        (lambda r: r["inventory"][0].update(missile="anvil"), "inventory.*missile.*valid"),
        (lambda r: r["inventory"][0]["release"].update(z0="-1 m"), r"release.z0.*\(0, 1000\] m"),
        (lambda r: r["inventory"][0]["case"].update(vmax=3.0), "set by the scenario"),
        (
            lambda r: (
                r["inventory"][0].update(x=["21 m", "29 m"], y=["-4 m", "4 m"]),
                r["inventory"][0]["release"].update(z0="5 m"),
            ),
            "lies inside a target",
        ),
        (lambda r: r["montecarlo"].update(monitor="silo"), "montecarlo.monitor"),
        (
            lambda r: r["montecarlo"].update(contact="corners"),
            r"montecarlo.contact: 'corners'; valid: \['reference_point', 'body_bound'\]",
        ),
        (
            lambda r: (
                r["inventory"][0].update(x=["-40 m", "19 m"]),
                r["inventory"][0]["release"].update(z0="5 m"),
                r["montecarlo"].update(contact="body_bound"),
            ),
            r"zone 'A'.*lies within the body's bounding radius 2.292 m of a target",
        ),
        (
            lambda r: r["montecarlo"].update(offset_sampling="gaussian"),
            r"montecarlo.offset_sampling: 'gaussian'; valid: \['uniform', 'importance'\]",
        ),
    ],
)
def test_scenario_errors_name_the_key(edit, message):
    raw = proof_raw()
    edit(raw)
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(raw)


def test_release_near_a_target_is_valid_for_the_reference_point():
    """The release 1 m west of the box refused with contact = "body_bound" (above) is valid
    for the reference point: the refusal is the bound's own rule."""
    raw = proof_raw()
    raw["inventory"][0].update(x=["-40 m", "19 m"])
    raw["inventory"][0]["release"].update(z0="5 m")
    assert scenario_from_dict(raw).contact == "reference_point"


# -- the proof -----------------------------------------------------------------------------------
def test_proof_scenario_against_quadrature(proof, reference):
    exact = _exact_hits_per_strike(reference)
    row = proof.targets.set_index("target").loc["box"]
    z = (row["hits_per_strike"] - exact) / row["sigma_per_strike"]
    print(
        f"exact {exact:.5f}, MC {row['hits_per_strike']:.5f} +- {row['sigma_per_strike']:.5f}, "
        f"z = {z:.2f}"
    )
    assert 0.3 < exact < 0.8  # a meaningful probability, not a degenerate one
    released = proof.strata["released"].sum() / proof.strata["samples"].sum()
    assert abs(released - RELEASED) < 3 * math.sqrt(
        RELEASED * (1 - RELEASED) / proof.strata["samples"].sum()
    )
    assert row["low_per_strike"] <= exact <= row["high_per_strike"]
    assert proof.strike_rate == pytest.approx(1e-10 * 10e3 * 4200.0)  # lambda L 2W [1/yr]
    assert row["per_year"] == pytest.approx(proof.strike_rate * row["hits_per_strike"])
    # every sample's target and face as the reference says, but for clipped edges: a path
    # whose chord through the box is shorter than about half a step (v dtmax / 2) may be
    # missed by the dip detection (tmjax.risk.targets, "Limit of the dip detection")
    s = proof.samples
    pred = _predicted(s, reference)
    got = np.where(s["target"] < 0, -1, np.where(s["face_name"] == "roof", 0, 1))
    assert (s["face_name"].isin(["roof", "west", "ground"])).all()
    bad = np.flatnonzero(got != pred)
    assert len(bad) <= 0.002 * len(s), bad
    for i in bad:
        r = s.iloc[i]
        z = next(k for k, v in ZONES.items() if v[2] == r["z0"])
        xh, xg = (float(f(r["vmax"])) for f in reference[z])
        edge = min(
            abs(r["site_x"] + xh - 30), abs(r["site_x"] + xh - 20), abs(r["site_x"] + xg - 20)
        )
        assert got[i] == -1 and pred[i] >= 0, "a false hit, not a missed graze"
        assert edge < 0.5 * r["impact_speed"] * 0.05, (i, edge)  # dtmax = 0.05 s (default)


def test_impact_state_against_scipy(proof):
    """The located impact on the west face and on the roof: position and velocity as the
    independent integration gives them."""
    s = proof.samples
    for face in ("west", "roof"):
        rows = s[s["face_name"] == face].head(3)
        assert len(rows) == 3
        for _, r in rows.iterrows():
            z = next(k for k, v in ZONES.items() if v[2] == r["z0"])
            xh, xg, v_roof, _ = _drift(r["vmax"], ZONES[z][3], ZONES[z][2])
            if face == "roof":
                assert r["z_impact"] == pytest.approx(8.0, abs=1e-6)
                assert r["site_x_impact"] == pytest.approx(r["site_x"] + xh, abs=1e-5)
                assert r["impact_speed"] == pytest.approx(np.hypot(*v_roof), rel=1e-6)
                assert r["normal_speed"] == pytest.approx(-v_roof[1], rel=1e-6)
            else:
                assert r["site_x_impact"] == pytest.approx(20.0, abs=1e-6)
                assert 0.0 <= r["z_impact"] <= 8.0


def test_stratified_estimator_unbiased_under_any_allocation(proof, reference):
    """Equal allocation (far from proportional: weights 1.8, 0.6, 1.2, 0.4) estimates the
    same quantity: inside its own interval too."""
    exact = _exact_hits_per_strike(reference)
    equal = run_risk(scenario_from_dict(proof_raw(allocation="equal", seed=11)), progress=False)
    row = equal.targets.set_index("target").loc["box"]
    assert row["low_per_strike"] <= exact <= row["high_per_strike"]
    assert (equal.strata["samples"].nunique(), proof.strata["samples"].nunique()) == (1, 4)
    # Neyman (the second round by w_k sigma_k from the first round's hits)
    neyman = run_risk(scenario_from_dict(proof_raw(allocation="neyman", seed=13)), progress=False)
    row = neyman.targets.set_index("target").loc["box"]
    print(
        f"neyman: {row['hits_per_strike']:.5f} +- {row['sigma_per_strike']:.5f}, samples "
        f"{neyman.strata['samples'].tolist()} (proportional {proof.strata['samples'].tolist()})"
    )
    assert row["low_per_strike"] <= exact <= row["high_per_strike"]
    assert neyman.strata["samples"].sum() == proof.strata["samples"].sum()
    assert neyman.strata["samples"].tolist() != proof.strata["samples"].tolist()


def test_interval_coverage_at_the_stated_rate(proof, reference):
    """The estimator and its 95 % interval over 4000 replications of the stratified design
    (hit indicators from the reference, the same allocation): coverage 0.95 +- 0.012
    (3.5 binomial sigma of 4000 replications)."""
    exact = _exact_hits_per_strike(reference)
    strata = proof.strata
    n = strata["samples"].to_numpy()
    rng = np.random.default_rng(0)
    reps = 4000
    counts = np.zeros((reps, len(strata)))
    for k, (_, st) in enumerate(strata.iterrows()):
        (x0, x1), (y0, y1), _, _, _ = ZONES[st["zone"]]
        V = rng.uniform(st["vmax_low"], st["vmax_high"], (reps, n[k]))
        px, py = rng.uniform(x0, x1, V.shape), rng.uniform(y0, y1, V.shape)
        xh, xg = reference[st["zone"]][0](V), reference[st["zone"]][1](V)
        released = np.abs(py - rng.uniform(-2100.0, 2100.0, V.shape)) < 2000.0  # the release rule
        counts[:, k] = (released & (np.abs(py) <= 5.0) & (px + xg >= 20) & (px + xh <= 30)).sum(
            axis=1
        )
    w = strata["weight"].to_numpy()
    p = counts / n
    value = (w * p).sum(axis=1)
    sigma = np.sqrt((w**2 * p * (1 - p) / (n - 1)).sum(axis=1))
    one = estimate(w, n, counts[0])  # the library's estimator is this arithmetic
    assert (one["estimate"], one["sigma"]) == pytest.approx((value[0], sigma[0]), rel=1e-12)
    cover = np.mean(np.abs(value - exact) <= 1.959963984540054 * sigma)
    assert abs(cover - 0.95) < 0.012, cover


def test_same_result_for_any_chunking_threads_and_the_resumable_path(proof, tmp_path):
    """Fixed seed: the first round of the proof scenario, again with another chunk size and one
    thread, and through tmjax.batch.run_sweep (chunked parts, then --resume of the finished
    round): bit-identical samples."""
    scenario = scenario_from_dict(proof_raw(rounds=1))
    a = run_risk(scenario, progress=False, chunk_size=37, threads=1).samples
    first = proof.samples.merge(a[["stratum", "sample"]], on=["stratum", "sample"])
    cols = [
        "stratum",
        "sample",
        "target",
        "face",
        "site_x_impact",
        "z_impact",
        "impact_speed",
        "kinetic_energy",
    ]
    pd.testing.assert_frame_equal(
        a[cols].reset_index(drop=True), first[cols].reset_index(drop=True)
    )
    c = run_risk(scenario, progress=False, out_dir=tmp_path, chunk_size=100).samples
    pd.testing.assert_frame_equal(a[cols].reset_index(drop=True), c[cols].reset_index(drop=True))
    d = run_risk(scenario, progress=False, out_dir=tmp_path, chunk_size=100, resume=True).samples
    pd.testing.assert_frame_equal(c[cols].reset_index(drop=True), d[cols].reset_index(drop=True))
    assert (tmp_path / "targets.csv").exists() and (
        tmp_path / "rounds" / "round-00000.parquet"
    ).exists()


def test_cli_runs_the_proof_file(tmp_path, capsys):
    """sweeps/risk/proof.toml is this module's scenario; ``tmjax risk`` runs it (one round)
    and writes the tables; a bad scenario exits 2 with the key named."""
    assert load_scenario(PROOF_FILE) == scenario_from_dict(proof_raw())
    out = tmp_path / "out"
    assert main(["risk", str(PROOF_FILE), "-o", str(out), "-q", "--max-rounds", "1"]) == 0
    targets = pd.read_csv(out / "targets.csv")
    assert list(targets["target"]) == ["box", "(any)"] and targets["hit_samples"].iloc[0] > 0
    assert "box" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(PROOF_FILE.read_text().replace('r1 = "2000 m"', 'r1 = "3 km"'))
    assert main(["risk", str(bad), "-o", str(out)]) == 2
    assert "hazard.r1" in capsys.readouterr().err


def test_exceedance_curves_and_stopping_rule(proof):
    """Exceedance at threshold 0 is the annual hit frequency, and never rises; the stopping
    rule ends a run once the relative error is reached (here after the first round)."""
    ex = proof.exceedance
    box = proof.targets.set_index("target").loc["box"]
    for _, g in ex[ex["target"] == "box"].groupby("quantity"):
        assert g["per_year"].iloc[0] == pytest.approx(box["per_year"])
        assert (np.diff(g["per_year"].to_numpy()) <= 0).all()
        assert (g["low_per_year"] <= g["per_year"]).all() and (
            g["per_year"] <= g["high_per_year"]
        ).all()
    raw = proof_raw(rounds=5)
    raw["montecarlo"].update(rel_error=0.5, min_hits=5)
    quick = run_risk(scenario_from_dict(raw), progress=False)
    assert quick.converged and len(quick.history) == 1
    assert quick.history["rel_error"].iloc[0] <= 0.5


def test_worked_example_scenario_is_valid():
    """sweeps/risk/small_plant.toml and its layout file load and validate (no compute)."""
    s = load_scenario(PROOF_FILE.with_name("small_plant.toml"))
    assert s.layout.names == ["reactor", "turbine_hall", "diesel_building", "storage_tank"]
    assert s.layout.face_label(2, 0) == "north-east"  # the diesel building is rotated 30 deg
    assert s.strike_rate == pytest.approx(1e-10 * 8e3 * 1000.0)
    assert len(s.strata()) == 5 * 3 and s.strata()["weight"].sum() == pytest.approx(170.0)


# -- importance sampling of the path offset ----------------------------------------------------
def _hit_probabilities(reference) -> np.ndarray:
    """P(hit | released) per stratum (intensity class x zone, the order of Scenario.strata) by
    the composite Simpson rule (4001 nodes per intensity class)."""
    v, _ = INTENSITY
    out = []
    for i in range(len(v) - 1):
        V = np.linspace(v[i], v[i + 1], 4001)
        for z, ((x0, x1), (y0, y1), _, _, _) in ZONES.items():
            xh, xg = reference[z][0](V), reference[z][1](V)
            lx = np.clip(np.minimum(30 - xh, x1) - np.maximum(20 - xg, x0), 0, None) / (x1 - x0)
            ly = max(0.0, min(5.0, y1) - max(-5.0, y0)) / (y1 - y0)
            h = V[1] - V[0]
            simpson = h / 3 * (lx[0] + lx[-1] + 4 * lx[1:-1:2].sum() + 2 * lx[2:-1:2].sum())
            out.append(ly * simpson / (v[i + 1] - v[i]))
    return np.asarray(out)


def _replicate(strata, n, reference, rng, reps, half_width, importance):
    """Replications of the proof design from the reference's hit indicators: per replication
    and stratum the sums S1 (likelihood ratios over the hits; the hit count for uniform
    sampling) and S2 (their squares). Uniform: d ~ U[-W, W], released iff |p_y - d| < k r1.
    Importance: d uniform over the releasing offsets, every sample released, ratio k r1 / W."""
    radius = 2000.0  # k r1 [m]
    s1, s2 = np.zeros((reps, len(strata))), np.zeros((reps, len(strata)))
    for k, (_, st) in enumerate(strata.iterrows()):
        (x0, x1), (y0, y1), _, _, _ = ZONES[st["zone"]]
        V = rng.uniform(st["vmax_low"], st["vmax_high"], (reps, n[k]))
        px, py = rng.uniform(x0, x1, V.shape), rng.uniform(y0, y1, V.shape)
        xh, xg = reference[st["zone"]][0](V), reference[st["zone"]][1](V)
        hit = (np.abs(py) <= 5.0) & (px + xg >= 20) & (px + xh <= 30)
        if importance:
            lr = radius / half_width
        else:
            lr = 1.0
            hit &= np.abs(py - rng.uniform(-half_width, half_width, V.shape)) < radius
        s1[:, k] = lr * hit.sum(axis=1)
        s2[:, k] = lr**2 * hit.sum(axis=1)
    return s1, s2


def test_importance_sampled_offset_against_quadrature(proof, reference):
    """The proof scenario with offset_sampling = "importance": every sample is released and
    carries the likelihood ratio k r1 / W = 2000 / 2100; the estimate brackets the exact
    value; every sample's verdict is the reference's (but for missed grazes, as in
    test_proof_scenario_against_quadrature)."""
    exact = _exact_hits_per_strike(reference)
    res = run_risk(scenario_from_dict(proof_raw(offset_sampling="importance")), progress=False)
    row = res.targets.set_index("target").loc["box"]
    uni = proof.targets.set_index("target").loc["box"]
    print(
        f"importance: {row['hits_per_strike']:.5f} +- {row['sigma_per_strike']:.5f} "
        f"(uniform {uni['hits_per_strike']:.5f} +- {uni['sigma_per_strike']:.5f}), "
        f"exact {exact:.5f}"
    )
    assert row["low_per_strike"] <= exact <= row["high_per_strike"]
    s = res.samples
    assert len(s) == res.strata["samples"].sum() == proof.strata["samples"].sum()
    assert (s["offset_weight"] == 2000.0 / 2100.0).all()
    # heading 0: the track's normal is +y, so the release rule is |p_y - d| < k r1 = 2000 m
    assert (np.abs(s["site_y"] - s["offset"]) < 2000.0).all() and s["offset"].abs().max() > 1900
    pred = _predicted(s, reference)
    got = np.where(s["target"] < 0, -1, np.where(s["face_name"] == "roof", 0, 1))
    bad = np.flatnonzero(got != pred)
    assert len(bad) <= 0.002 * len(s), bad
    assert ((got[bad] == -1) & (pred[bad] >= 0)).all(), "a false hit, not a missed graze"
    # the weighted estimate is the hits' sum of ratios over the samples, stratum by stratum
    w = res.strata["weight"].to_numpy()
    c = np.bincount(s.loc[s["target"] == 0, "stratum"], minlength=len(w))
    lr = 2000.0 / 2100.0
    e = estimate(w, res.strata["samples"], lr * c, squares=lr**2 * c, hits=c)
    assert (e["estimate"], e["sigma"], e["hits"]) == pytest.approx(
        (row["hits_per_strike"], row["sigma_per_strike"], row["hit_samples"]), rel=1e-12
    )


def test_importance_sampling_unbiased_coverage_and_gain(proof, reference):
    """4000 replications of the importance-sampled design (reference hit indicators, the
    proof's allocation): the mean is the exact value (within 4 standard errors of the mean),
    the 95 % interval covers it at 0.95 +- 0.012 (3.5 binomial sigma), and the variance at
    equal samples is below the uniform design's by the ratio that the per-stratum hit
    probabilities predict, sum w^2 q p (1 - q p) / n over sum w^2 q^2 p (1 - p) / n
    (q = 2 k r1 / 2W, the release probability), within 10 % (4000 replications estimate a
    variance to ~2.2 %, 1 sigma). Measured for the proof's window W = 2100 m and a wide one,
    W = 10.5 km (q = 0.19)."""
    exact = _exact_hits_per_strike(reference)
    strata = proof.strata
    n = strata["samples"].to_numpy()
    w = strata["weight"].to_numpy()
    p_hit = _hit_probabilities(reference)
    reps = 4000
    rng = np.random.default_rng(1)
    ratios = {}
    for half_width in (2100.0, 10500.0):
        results = {}
        for importance in (False, True):
            s1, s2 = _replicate(strata, n, reference, rng, reps, half_width, importance)
            value = (w * s1 / n).sum(axis=1)
            var_k = np.maximum(s2 - s1**2 / n, 0.0) / (n - 1)
            sigma = np.sqrt((w**2 * var_k / n).sum(axis=1))
            results[importance] = (value, sigma)
        value, sigma = results[True]
        lr = 2000.0 / half_width
        one = estimate(w, n, s1[0], squares=s2[0], hits=s1[0] / lr, bound_scale=lr)
        assert (one["estimate"], one["sigma"]) == pytest.approx((value[0], sigma[0]), rel=1e-12)
        scale = 2100.0 / half_width  # E[H] of the wide window is the proof's times 2100 / W
        assert abs(value.mean() - exact * scale) < 4 * value.std(ddof=1) / math.sqrt(reps)
        cover = np.mean(np.abs(value - exact * scale) <= 1.959963984540054 * sigma)
        assert abs(cover - 0.95) < 0.012, cover
        u_value = results[False][0]
        assert abs(u_value.mean() - exact * scale) < 4 * u_value.std(ddof=1) / math.sqrt(reps)
        measured = u_value.var(ddof=1) / value.var(ddof=1)
        q = lr
        predicted = np.sum(w**2 * q * p_hit * (1 - q * p_hit) / n) / np.sum(
            w**2 * q**2 * p_hit * (1 - p_hit) / n
        )
        print(
            f"W = {half_width:g} m: IS mean {value.mean():.5f} (exact {exact * scale:.5f}), "
            f"coverage {cover:.4f}, variance ratio uniform / IS at equal samples "
            f"{measured:.3f} (predicted {predicted:.3f}), at equal flights {measured * q:.3f}"
        )
        assert measured == pytest.approx(predicted, rel=0.10)
        ratios[half_width] = measured
    assert ratios[2100.0] > 1.0 and ratios[10500.0] > 4.0


# -- objects at rest: the lift-off model -------------------------------------------------------
#: The at-rest scenario: a light plank (flat, broadside to the uniform wind along +x) whose
#: on-ground lift equals its weight at V* = 40 m/s (tests/test_liftoff.py's closed form), in a
#: yard 1-9 m west of a wall. Lift ~ V^2: below 30 m/s it carries at most 56 % of the weight
#: (the plank may slide, it cannot lift); from 44 m/s at least 121 %: it lifts at once.
REST_V_STAR = 40.0  # [m/s]
REST_DENSITY = 1.2  # [kg/m^3]
REST_T_MAX = 1.5  # [s] on the ground, then in flight (tests/test_liftoff.py's cases)


def _plank_lift_mass() -> float:
    """The plank mass [kg] whose weight the on-ground lift q A C_L carries at V*: C_L of the
    flat plank broadside at the lowest ground table (C-20 increment, tmjax.ground_effect),
    A the plank's reference area."""
    from tmjax.ground_effect import COEFFICIENTS, ground_model
    from tmjax.missiles import make_body

    cl = np.asarray(ground_model("plank").increments)[-1, 0, -1][COEFFICIENTS.index("CL")]
    area = float(make_body("plank").area)
    return 0.5 * REST_DENSITY * REST_V_STAR**2 * area * float(cl) / G0


def rest_raw(vmax, samples=32) -> dict:
    raw = proof_raw(samples=samples, rounds=1)
    raw["hazard"]["intensity"] = {
        "vmax": [f"{v} m/s" for v in vmax],
        "exceedance": [1.0, 0.0],
    }
    raw["inventory"] = [
        {
            "zone": "yard",
            "missile": "plank",
            "count": 10,
            "x": ["-10 m", "-2 m"],
            "y": ["-5 m", "5 m"],
            "at_rest": True,
            "case": {
                "mass": _plank_lift_mass(),
                "density": REST_DENSITY,
                "friction": 2.0,
                "t_max": REST_T_MAX,
            },
            "release": {"yaw": "90 deg"},
        }
    ]
    wall = {"name": "wall", "centre": ["4 m", "0 m"], "size": ["10 m", "60 m", "10 m"]}
    raw["targets"] = {"box": [wall]}
    return raw


@pytest.fixture(scope="module")
def at_rest():
    weak = scenario_from_dict(rest_raw((20.0, 30.0)))
    strong = scenario_from_dict(rest_raw((44.0, 50.0)))
    return {
        "weak": (weak, run_risk(weak, progress=False)),
        "strong": (strong, run_risk(strong, progress=False)),
    }


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda e: e.update(at_rest="yes"), r"inventory\[0\] \(yard\).at_rest: 'yes'; valid: true"),
        (
            lambda e: e["release"].update(z0="2 m"),
            r"release: \['z0'\] not allowed with at_rest = true",
        ),
        (
            lambda e: e["case"].update(dof=3, ground_effect="off", flight_parameter=0.05),
            r"inventory zone 'yard' \(plank\).*liftoff needs dof = 6",
        ),
        (
            lambda e: (e.update(missile="rg176_sphere"), e["case"].update(ground_effect="off")),
            "is a sphere; liftoff needs a cylinder, plank, box or car",
        ),
    ],
)
def test_at_rest_entry_errors_name_the_key(edit, message):
    raw = rest_raw((20.0, 30.0))
    edit(raw["inventory"][0])
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(raw)


def test_objects_at_rest_weak_tornado_lifts_nothing(at_rest):
    """Below V*: every released plank stays on the ground (ground_status "no_liftoff"), none
    is flown, no target is hit: the estimate is 0 with the conservative zero-hit bound."""
    _, res = at_rest["weak"]
    s = res.samples
    assert len(s) > 0 and (s["ground_status"] == "no_liftoff").all()
    assert (~s["lifted"].astype(bool)).all() and (s["target"] == -1).all()
    assert (s["target_name"] == "(at rest)").all() and (s["status"] == "not_flown").all()
    box = res.targets.set_index("target").loc["wall"]
    assert box["hit_samples"] == 0 and box["hits_per_strike"] == 0.0
    assert box["upper_zero_hits_per_year"] > 0.0


def test_objects_at_rest_strong_tornado_lift_and_hit(at_rest):
    """Above V*: every released plank lifts within 0.5 s (lift 1.2-1.6 W: 2 cm up at
    (L - W)/m >= 0.2 g takes < 0.15 s), flies downwind from its lift-off point and either
    strikes the wall's west face (at x = -1 m, below its 10 m roof) or lands short of it;
    the estimate is the hit samples' share, inside its interval."""
    _, res = at_rest["strong"]
    s = res.samples
    assert (s["ground_status"] == "liftoff").all() and s["lifted"].astype(bool).all()
    assert (s["liftoff_time"] < 0.5).all() and (s["status"] == "ok").all()
    hits = s[s["target"] == 0]
    print(f"at rest, V 44-50 m/s: {len(s)} released, {len(hits)} hit the wall")
    assert 0 < len(hits) < len(s)
    assert (hits["face_name"] == "west").all()
    assert np.allclose(hits["site_x_impact"], -1.0, atol=1e-6)
    assert ((hits["z_impact"] >= 0.0) & (hits["z_impact"] <= 10.0)).all()
    ground = s[s["target"] == -1]
    assert (ground["site_x_impact"] < -1.0).all() and np.allclose(ground["z_impact"], 0, atol=1e-6)
    box = res.targets.set_index("target").loc["wall"]
    share = 10 * len(hits) / res.strata["samples"].sum()  # count 10 x hits / samples
    assert box["hits_per_strike"] == pytest.approx(share, rel=1e-12)


def test_objects_at_rest_fly_as_tmjax_liftoff_flies_them(at_rest):
    """The restart from the lift-off state is tmjax.liftoff's: for samples that land short
    of the wall (the risk flight ends on the ground, where its clearance is z), tmjax.liftoff
    with its own flight gives the same impact point (from the rest position) and speed."""
    from tmjax.liftoff import liftoff

    scenario, res = at_rest["strong"]
    s = res.samples
    ground = s[s["target"] == -1].head(3)
    assert len(ground) == 3
    st = scenario.strata().iloc[0]
    frame = sample_stratum(scenario, st, 0, int(res.strata["samples"].iloc[0]))
    frame = frame.set_index("sample").loc[ground["sample"]]
    ref = liftoff(frame[case_columns(frame)].reset_index(drop=True))
    rest_x = ground["site_x"].to_numpy() - ground["ground_x"].to_numpy()  # the rest position
    assert np.allclose(rest_x, frame["site_x"].to_numpy(), atol=1e-12)
    assert (ref["status"] == "ok").all()
    np.testing.assert_allclose(
        ground["site_x_impact"].to_numpy() - rest_x, ref["x_impact"].to_numpy(), atol=1e-6
    )
    np.testing.assert_allclose(
        ground["impact_speed"].to_numpy(), ref["impact_speed"].to_numpy(), rtol=1e-6
    )


# -- body extent: the upper bound -------------------------------------------------------------
def _curve_levels(V, fp, z0, levels):
    """X at the heights ``levels`` (descending from z0 to 0) of the point mass's curve in
    the uniform wind V (SciPy DOP853, rtol 1e-11; the height falls monotonically)."""

    def f(t, y):
        rx, rz = V - y[2], -y[3]
        k = 0.5 * RHO_AIR_REPORT * fp * math.hypot(rx, rz)
        return [y[2], y[3], k * rx, k * rz - G0]

    at_ground = lambda t, y: y[1]  # noqa: E731
    at_ground.terminal = True
    sol = solve_ivp(
        f,
        (0, 60),
        [0.0, z0, 0.0, 0.0],
        events=[at_ground],
        rtol=1e-11,
        atol=1e-11,
        method="DOP853",
        dense_output=True,
    )
    t = np.linspace(0.0, sol.t_events[0][0], 20001)
    x, z = sol.sol(t)[:2]
    return np.interp(levels, z[::-1], x[::-1])


@pytest.fixture(scope="module")
def curves():
    """Per zone: the heights (801 levels) and a spline in V of X at each level."""
    vs = np.linspace(INTENSITY[0][0], INTENSITY[0][-1], 101)
    out = {}
    for z, (_, _, z0, fp, _) in ZONES.items():
        levels = np.linspace(z0, 0.0, 801)
        xs = np.array([_curve_levels(v, fp, z0, levels) for v in vs])
        out[z] = (levels, CubicSpline(vs, xs, axis=0))
    return out


def _segment_rectangle_distance(x, z, rect=(20.0, 30.0, 0.0, 8.0)) -> np.ndarray:
    """Per row, the distance [m] of the polyline (x[i], z[i]) to the rectangle (0 if it
    enters): the smallest of the vertices' distances and of the corners' distances to each
    segment (a segment's nearest point to a convex polygon outside it is an end or the
    foot of a corner)."""
    x0, x1, z0, z1 = rect
    dx = np.maximum(np.maximum(x0 - x, x - x1), 0.0)
    dz = np.maximum(np.maximum(z0 - z, z - z1), 0.0)
    best = np.hypot(dx, dz).min(axis=1)
    ax, az, bx, bz = x[:, :-1], z[:, :-1], x[:, 1:], z[:, 1:]
    ex, ez = bx - ax, bz - az
    length2 = np.maximum(ex * ex + ez * ez, 1e-300)
    for cx, cz in ((x0, z1), (x1, z1), (x0, z0), (x1, z0)):
        s = np.clip(((cx - ax) * ex + (cz - az) * ez) / length2, 0.0, 1.0)
        best = np.minimum(best, np.hypot(ax + s * ex - cx, az + s * ez - cz).min(axis=1))
    return best


IMPACT = ["site_x_impact", "site_y_impact", "z_impact"]


def test_body_bound_inflates_targets_by_the_bounding_radius(proof, curves):
    """montecarlo.contact = "body_bound" on the proof scenario: every target is inflated by
    the pipe's bounding radius R = sqrt((L/2)^2 + (d/2)^2) = 2.2917 m (column target_margin),
    i.e. O's contact with the box's Minkowski sum with a ball of radius R. The reference: a
    sample hits iff its curve (independent SciPy integration) comes within
    R' = sqrt(R^2 - (|p_y| - 5)^2) of the box's x-z rectangle (R' = R for |p_y| <= 5), the
    section of that sum at y = p_y. Every verdict agrees but for missed grazes (a chord
    through the inflated box shorter than half a step, as in the uncovered edges of
    test_proof_scenario_against_quadrature), the impact point is R from the box, every
    hit of the reference point is a hit here, and the estimate exceeds the reference
    point's (the upper bound of docs/risk.md, "Body extent: the upper bound")."""
    from tmjax.risk.scenario import body_radius

    R = body_radius("pipe12")
    assert R == pytest.approx(math.hypot(0.5 * 15 * 0.3048, 0.5 * 12.75 * 0.0254), rel=1e-12)
    raw = proof_raw()
    raw["montecarlo"]["contact"] = "body_bound"
    res = run_risk(scenario_from_dict(raw), progress=False)
    s = res.samples
    assert (s["target_margin"] == R).all()
    # the same samples as the reference-point run (same seed): a superset of its hits
    both = proof.samples.merge(s, on=["stratum", "sample"], suffixes=("_o", "_r"))
    assert len(both) == len(s) == len(proof.samples)
    assert not ((both["target_o"] == 0) & (both["target_r"] != 0)).any()
    # the reference verdict per sample
    pred_gap = np.full(len(s), np.inf)  # (distance of the curve to the section) - R'
    for z, (levels, spline) in curves.items():
        sel = (s["z0"] == ZONES[z][2]).to_numpy()
        xs = s.loc[sel, "site_x"].to_numpy()[:, None] + spline(s.loc[sel, "vmax"].to_numpy())
        zs = np.broadcast_to(levels, xs.shape)
        over = np.abs(s.loc[sel, "site_y"].to_numpy()) - 5.0
        r_sec = np.sqrt(np.maximum(R**2 - np.maximum(over, 0.0) ** 2, 0.0))
        gap = _segment_rectangle_distance(xs, zs) - r_sec
        pred_gap[sel] = np.where(over < R, gap, np.inf)
    got = (s["target"] == 0).to_numpy()
    pred = pred_gap < 0.0
    bad = np.flatnonzero(got != pred)
    depth = -pred_gap[bad]
    print(
        f"body bound: {got.sum()} hits of {len(s)} (reference point: "
        f"{(proof.samples['target'] == 0).sum()}), {len(bad)} disagreements, depths {depth}"
    )
    assert len(bad) <= 0.005 * len(s), bad
    # a false hit only within the polyline's accuracy; a miss only for a shallow graze: a
    # chord 2 sqrt(2 R' delta) through the rounded edge shorter than v dtmax / 2
    assert (depth[got[bad]] > -1e-3).all(), "a false hit"
    for i in bad[~got[bad]]:
        chord_bound = 0.5 * float(s["max_speed"].iloc[i]) * 0.05  # dtmax = 0.05 s (default)
        assert 2.0 * math.sqrt(2.0 * R * max(-pred_gap[i], 0.0)) < chord_bound, i
    hits = s[s["target"] == 0]
    layout = scenario_from_dict(raw).layout
    d = [float(target_distances(layout, np.asarray(p))[0]) for p in hits[IMPACT].to_numpy()]
    np.testing.assert_allclose(d, R, atol=1e-6)
    assert set(hits["face_name"]) <= {"roof", "west", "north", "south"}
    assert {"roof", "west"} <= set(hits["face_name"])
    box, box_o = (r.targets.set_index("target").loc["box"] for r in (res, proof))
    assert box["hits_per_strike"] > box_o["hits_per_strike"]
