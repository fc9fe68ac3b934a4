"""Lift-off of objects at rest: thresholds and a lift-off map (docs/ground_effect.md §3).

Run from the repository root:  python sweeps/liftoff/study.py [--quick]

1. The car at rest where the report's Table 4-11 runs 10-17 put it (JPL tornado, r1 = 0.1
   mi, just inside r1 on the four sides of the centre, u_tc 30-70 mph): lifted or not at
   the report's V_max = 225 mph, and the smallest V_max that lifts it (bisection).
2. The pole lying across the track of the Region I storm of Table 4-2 run 8 (290 mph,
   r1 150 ft, u_tc 70 mph): lifted or not, and its threshold.
3. A lift-off map of the car over release positions relative to the JPL tornado's track
   (storm moving east; the object north/south of the track and ahead of the centre):
   lift-off time where it lifts, written to sweeps/liftoff/liftoff_map.png.

Results are written to sweeps/liftoff/results.md (with the timings of this run, the date,
the commit and the machine's load) and the map's grid to sweeps/liftoff/liftoff_map.csv
(lift-off time per placement, NaN where the car stays), so a later run can be compared
placement by placement.
"""

import datetime
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import tmjax
import tmjax.ground_effect
from tmjax.liftoff import liftoff, liftoff_threshold
from tmjax.units import FOOT, MPH

HERE = Path(__file__).parent
QUICK = "--quick" in sys.argv
JPL = dict(vmax=225 * MPH, r1=528 * FOOT, wind_field="report", t_max=20.0)


#: the pole of Table 4-2 runs 8-12 (1124 lb) lying across the track of run 8's Region I storm
POLE = dict(
    missile="pole",
    vmax=290 * MPH,
    r1=150 * FOOT,
    utc=70 * MPH,
    xtc0=-149.5 * FOOT,
    ytc0=0.0,
    yaw=90.0,
    t_max=20.0,
    mass=1124 * 0.45359237,
)


def map_cases(n: int):
    """(xs, ys, cases) of the lift-off map: the car at rest, yaw 0, V_max 130 m/s, the storm
    centre on an n x n grid of x_tc0 (west of the object < 0) and y_tc0 (north > 0), per r1."""
    ys = np.linspace(-2.0, 2.0, n) * JPL["r1"]  # object north (+) / south (-) of the track, per r1
    xs = np.linspace(-1.5, 0.5, n) * JPL["r1"]  # storm centre west (-) of the object
    cases = [
        dict(
            missile="car",
            **{**JPL, "vmax": 130.0},
            utc=30 * MPH,
            xtc0=float(x),
            ytc0=float(y),
            yaw=0.0,
        )
        for y in ys
        for x in xs
    ]
    return xs, ys, cases


def car_report_runs():
    """Table 4-11 runs 10-17 as objects at rest (z0 and the velocities are not used)."""
    rows = []
    for run, utc, xtc0, ytc0, yaw, roll in (
        (10, 30, -527.5, 0, 0, 0),
        (11, 50, -527.5, 0, 0, 0),
        (12, 70, -527.5, 0, 0, 0),
        (13, 30, 0, -527.5, 0, 0),
        (14, 30, 527.5, 0, 0, 0),
        (15, 30, 0, 527.5, 0, 0),
        (16, 30, -527.5, 0, 90, 0),
        (17, 70, -527.5, 0, 90, 0),
    ):
        rows.append(
            dict(
                run=run,
                case=dict(
                    missile="car",
                    **JPL,
                    utc=utc * MPH,
                    xtc0=xtc0 * FOOT,
                    ytc0=ytc0 * FOOT,
                    yaw=float(yaw),
                    roll=float(roll),
                ),
            )
        )
    return rows


def _write(lines):
    (HERE / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines), flush=True)


def _provenance() -> list[str]:
    """Date, commit, where the engine was imported from (and, if from this working tree,
    whether its files differ from the commit) and the load."""
    root = HERE.parents[1]

    def git(*args):
        return subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, check=False
        ).stdout.strip()

    engine = Path(tmjax.__file__).resolve().parent
    if engine.is_relative_to(root):
        dirty = git("status", "--porcelain", "--", "tmjax").replace("\n", "; ")
        source = f"this working tree{' (modified: ' + dirty + ')' if dirty else ''}"
    else:
        source = "a copy of tmjax outside this working tree (PYTHONPATH)"
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return [
        f"Run {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, repository at "
        f"{git('rev-parse', '--short', 'HEAD')}, engine from {source}; load average at the "
        f"start {load} ({os.cpu_count()} cores); ground effect on, height rule "
        f"{tmjax.ground_effect.default_height_rule()!r}.",
        "",
    ]


def main():
    lines = ["# Lift-off study (sweeps/liftoff/study.py)", "", *_provenance()]
    t0 = time.time()
    runs = car_report_runs()
    res = liftoff([r["case"] for r in runs], flight=False)
    lines += [
        "## Car at rest, Table 4-11 runs 10-17 placements, V_max = 225 mph",
        "",
        "| run | u_tc mph | x_tc0 ft | y_tc0 ft | yaw | lifted | lift-off s | "
        "max ground speed ft/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r, (_, row) in zip(runs, res.iterrows(), strict=True):
        c = r["case"]
        lines.append(
            f"| {r['run']} | {c['utc'] / MPH:.0f} | {c['xtc0'] / FOOT:.1f} | "
            f"{c['ytc0'] / FOOT:.1f} | "
            f"{c['yaw']:.0f} | {row['lifted']} | {row['liftoff_time']:.2f} | "
            f"{row['ground_max_speed'] / FOOT:.1f} |"
        )
    lines += ["", f"(wall {time.time() - t0:.0f} s)", ""]
    _write(lines)
    t1 = time.time()
    lines += [
        "## Thresholds: smallest V_max that lifts the object (bisection)",
        "",
        "| object | storm | placement | V_max threshold mph | bracket mph | evaluations |",
        "|---|---|---|---|---|---|",
    ]
    rounds = 1 if QUICK else 2
    for name, case in (
        ("car, run 10 placement, yaw 0", runs[0]["case"]),
        ("car, run 16 placement, yaw 90", runs[6]["case"]),
        ("pole lying across the track", POLE),
    ):
        out = liftoff_threshold(case, bracket=(30.0, 150.0), rounds=rounds, points=7)
        storm = f"r1 {case['r1'] / FOOT:.0f} ft, u_tc {case['utc'] / MPH:.0f} mph"
        lines.append(
            f"| {name} | {storm} | x_tc0 {case['xtc0'] / FOOT:.1f} ft, "
            f"y_tc0 {case['ytc0'] / FOOT:.1f} ft | "
            f"{out['threshold'] / MPH:.0f} | {out['lo'] / MPH:.0f}-{out['hi'] / MPH:.0f} | "
            f"{out['evaluations']} |"
        )
    lines += ["", f"(wall {time.time() - t1:.0f} s)", ""]
    _write(lines)
    t2 = time.time()
    n = 5 if QUICK else 9
    xs, ys, cases = map_cases(n)
    res = liftoff(cases, flight=False)
    t_lift = res["liftoff_time"].to_numpy().reshape(n, n)
    grid = res[["xtc0", "ytc0", "lifted", "liftoff_time", "ground_max_speed"]].copy()
    grid.insert(0, "y_over_r1", np.repeat(ys / JPL["r1"], n))
    grid.insert(0, "x_over_r1", np.tile(xs / JPL["r1"], n))
    grid.to_csv(HERE / ("liftoff_map_quick.csv" if QUICK else "liftoff_map.csv"), index=False)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    im = ax.pcolormesh(
        xs / JPL["r1"],
        ys / JPL["r1"],
        np.where(np.isfinite(t_lift), t_lift, np.nan),
        shading="nearest",
        cmap="viridis",
    )
    ax.contour(
        xs / JPL["r1"], ys / JPL["r1"], np.isfinite(t_lift).astype(float), levels=[0.5], colors="k"
    )
    fig.colorbar(im, label="lift-off time [s] (blank: stays on the ground)")
    ax.set_xlabel("initial storm centre x_tc0 / r1 (west of the object < 0)")
    ax.set_ylabel("initial storm centre y_tc0 / r1")
    ax.set_title("Car at rest, yaw 0: lift-off, V_max 130 m/s, r1 0.1 mi, u_tc 30 mph")
    fig.tight_layout()
    fig.savefig(HERE / "liftoff_map.png", dpi=120)
    lines += [
        "## Lift-off map (liftoff_map.png)",
        "",
        f"{int(np.isfinite(t_lift).sum())} of {n * n} placements lift off "
        f"(car, yaw 0, V_max 130 m/s = 291 mph, r1 0.1 mi, u_tc 30 mph).",
        "",
        f"(wall {time.time() - t2:.0f} s, tmjax {tmjax.__version__})",
        "",
    ]
    t3 = time.time()
    flown = liftoff([{**runs[0]["case"], "vmax": 150.0}])  # the whole chain: ground phase + flight
    row = flown.iloc[0]
    lines += [
        "## Ground phase and flight: car, run 10 placement, V_max = 150 m/s",
        "",
        "| lifted | lift-off s | z at lift-off ft | w at lift-off ft/s | max speed ft/s | "
        "max height ft | impact time s | range ft | status |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {row['lifted']} | {row['liftoff_time']:.2f} | {row['liftoff_z'] / FOOT:.2f} | "
        f"{row['liftoff_w'] / FOOT:.1f} | {row['max_speed'] / FOOT:.1f} | "
        f"{row['max_height'] / FOOT:.1f} | "
        f"{row['impact_time']:.2f} | {row['range'] / FOOT:.1f} | {row['status']} |",
        "",
        f"(wall {time.time() - t3:.0f} s)",
        "",
    ]
    (HERE / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
