"""Step counts and outputs of near-ground cases, for the ground model's kink surfaces.

docs/ground_effect.md §4 ("Kinks of the ground model"): with ``ground_effect = "on"`` the
height-interpolation nodes (measured heights, the blend to free air) and the ground
tables' attitude nodes are declared to the solver as kink surfaces
(``tmjax.ground_effect.ground_kink_distances``). This script runs a fixed set of cases and
writes their outputs and step counts, so that two engine versions can be compared (the
other engine's ``tmjax`` extracted by ``git archive <commit> tmjax`` into a directory
$OTHER, put first on the path):

    PYTHONPATH=$OTHER nice -n 10 python sweeps/liftoff/ground_kinks.py run --out before.csv
    nice -n 10 python sweeps/liftoff/ground_kinks.py run --out after.csv
    python sweeps/liftoff/ground_kinks.py compare before.csv after.csv

Cases (seeded, 48 per group, default solver settings: rtol 1e-8, kink steps on):

* ``pipe12`` on: Table 4-3's "aero, pile" release (the 12-in pipe at rest, pitched nose up
  into the wind, ``jpl1978``), pitch 20-70 deg, yaw 160-200 deg, z0 1.5-3 m;
* ``plank`` on and ``car`` on: released at rest, any yaw, pitch within +-10 deg, just
  inside r1 on a random side; the plank 0.6-3 m up at any roll within +-90 deg, the car
  upright 1.5-3.5 m up (its lowest point 0.3-2.4 m);
* ``pipe12`` off and ``car`` off: the same cases with ground effect off (every output
  and step count must be bit-identical between versions).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import pandas as pd

from tmjax.units import FOOT, MPH

#: cases per group
N_CASES = 48
#: the JPL tornado of Table 4-3 (r1 0.1 mi, V_max 225 mph, u_tc 30 mph)
JPL = dict(vmax=225 * MPH, r1=528 * FOOT, utc=30 * MPH, wind_field="report", t_max=20.0)
OUTPUTS = (
    "max_speed",
    "max_height",
    "max_range",
    "range",
    "impact_speed",
    "impact_time",
    "x_impact",
    "y_impact",
)


def cases() -> pd.DataFrame:
    rows = []
    for group, missile, ground in (
        ("pipe12-on", "pipe12", "on"),
        ("plank-on", "plank", "on"),
        ("car-on", "car", "on"),
        ("pipe12-off", "pipe12", "off"),
        ("car-off", "car", "off"),
    ):
        rng = np.random.default_rng(15 + len(missile))  # same draws for on and off
        for _ in range(N_CASES):
            side = rng.uniform(0.0, 2.0 * np.pi)
            offset = 0.999 * JPL["r1"]
            case = dict(
                group=group,
                missile=missile,
                ground_effect=ground,
                **JPL,
                xtc0=float(-offset * np.cos(side)),
                ytc0=float(-offset * np.sin(side)),
                u0=0.0,
                w0=0.0,
            )
            if missile == "pipe12":
                case.update(
                    regime="supercritical",
                    formulation="jpl1978",
                    pitch=float(rng.uniform(20.0, 70.0)),
                    yaw=float(rng.uniform(160.0, 200.0)),
                    z0=float(rng.uniform(1.5, 3.0)),
                )
            else:
                case.update(
                    yaw=float(rng.uniform(0.0, 360.0)),
                    pitch=float(rng.uniform(-10.0, 10.0)),
                    roll=float(rng.uniform(-90.0, 90.0) if missile == "plank" else 0.0),
                    z0=float(
                        rng.uniform(0.6, 3.0) if missile == "plank" else rng.uniform(1.5, 3.5)
                    ),
                )
            rows.append(case)
    return pd.DataFrame(rows)


def run(out: str, groups=None) -> None:
    import tmjax

    frame = cases()
    if groups:
        frame = frame[frame["group"].isin(groups)]
    parts = []
    for group, sub in frame.groupby("group", sort=False):
        t0 = time.time()
        res = tmjax.simulate(
            sub.drop(columns="group").dropna(axis=1, how="all").reset_index(drop=True)
        )
        res.insert(0, "group", group)
        parts.append(res)
        print(
            f"{group}: {len(sub)} cases, {time.time() - t0:.0f} s wall, steps "
            f"{res['steps'].sum()}, rejected {res['rejected_steps'].sum()}",
            flush=True,
        )
    result = pd.concat(parts, ignore_index=True)
    result.attrs = {}
    result.to_csv(out, index=False, float_format="%.17g")
    print(f"tmjax from {tmjax.__file__}; wrote {out}")


def compare(before: str, after: str) -> None:
    a, b = pd.read_csv(before), pd.read_csv(after)
    print(
        "| group | cases | status ok before / after | accepted before / after | "
        "rejected before / after | max rel. diff of outputs | bit-identical |"
    )
    print("|---|---|---|---|---|---|---|")
    for group in [g for g in a["group"].unique() if g in set(b["group"])]:
        x, y = a[a["group"] == group], b[b["group"] == group]
        rel = 0.0
        for c in OUTPUTS:
            u, v = x[c].to_numpy(float), y[c].to_numpy(float)
            scale = np.maximum(np.abs(u), 1e-3)
            rel = max(rel, float(np.nanmax(np.abs(u - v) / scale)))
        same = all(
            np.array_equal(x[c].to_numpy(), y[c].to_numpy(), equal_nan=x[c].dtype.kind == "f")
            for c in (*OUTPUTS, "steps", "rejected_steps", "status")
        )
        print(
            f"| {group} | {len(x)} | {(x['status'] == 'ok').sum()} / {(y['status'] == 'ok').sum()} "
            f"| {x['steps'].sum()} / {y['steps'].sum()} "
            f"| {x['rejected_steps'].sum()} / {y['rejected_steps'].sum()} | {rel:.1e} | {same} |"
        )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", required=True)
    r.add_argument("--groups", nargs="*", help="only these groups (default: all)")
    c = sub.add_parser("compare")
    c.add_argument("before")
    c.add_argument("after")
    args = ap.parse_args(argv)
    if args.command == "run":
        run(args.out, args.groups)
    else:
        compare(args.before, args.after)


if __name__ == "__main__":
    main(sys.argv[1:])
