"""The lift-off study's cases at full precision, to compare two engines case by case.

sweeps/liftoff/study.py prints its figures to 0.1 ft/s and a bisection bracket; this runs
the same cases through :func:`tmjax.liftoff` (ground phase and flight) and writes every
output to 12 digits, so that a rerun with another engine (PYTHONPATH pointing at a
directory where ``git archive <commit> tmjax`` was extracted) can be compared row by row:

    PYTHONPATH=$ENGINE_A python sweeps/liftoff/study_cases.py a.csv
    PYTHONPATH=$ENGINE_B python sweeps/liftoff/study_cases.py b.csv
    python sweeps/liftoff/study_cases.py --compare a.csv b.csv

Cases (93): the car at rest at the eight Table 4-11 runs 10-17 placements (225 mph); the
car at the run-10 placement at V_max 148 and 150 m/s (either side of its threshold; 150
m/s is the study's whole-chain case); the 81 placements of the lift-off map (V_max 130 m/s); the
pole across the Region I track at 306 and 310 mph (either side of its threshold).
"""

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))

import study  # noqa: E402  (the study's cases)

from tmjax.units import MPH  # noqa: E402

COLUMNS = [
    "label",
    "lifted",
    "liftoff_time",
    "liftoff_z",
    "liftoff_w",
    "liftoff_pitch",
    "liftoff_roll",
    "ground_max_speed",
    "ground_x",
    "ground_y",
    "max_speed",
    "max_height",
    "range",
    "impact_time",
    "status",
]


def cases() -> tuple[list[dict], list[dict]]:
    runs = study.car_report_runs()
    cars = [dict(r["case"], label=f"run{r['run']}@225mph") for r in runs]
    cars += [dict(runs[0]["case"], vmax=v, label=f"run10@{v:g}m/s") for v in (148.0, 150.0)]
    r1 = study.JPL["r1"]
    cars += [
        dict(c, label=f"map {c['xtc0'] / r1:+.2f},{c['ytc0'] / r1:+.2f}")
        for c in study.map_cases(9)[2]
    ]
    poles = [dict(study.POLE, vmax=v * MPH, label=f"pole@{v:g}mph") for v in (306.0, 310.0)]
    return cars, poles


def run(out: str) -> None:
    import tmjax
    from tmjax.liftoff import liftoff

    t0 = time.time()
    parts = []
    for group in cases():
        labels = [c.pop("label") for c in group]
        res = liftoff(group)
        res.insert(0, "label", labels)
        parts.append(res)
    frame = pd.concat(parts, ignore_index=True)[COLUMNS]
    frame.to_csv(out, index=False, float_format="%.12g")
    print(f"tmjax from {tmjax.__file__}: {time.time() - t0:.0f} s wall; wrote {out}")


def compare(before: str, after: str) -> None:
    a, b = pd.read_csv(before), pd.read_csv(after)
    assert list(a["label"]) == list(b["label"])
    print(f"lifted differs in {(a['lifted'] != b['lifted']).sum()} of {len(a)} cases")
    print("| output | cases | largest abs. change | largest rel. change | where |")
    print("|---|---|---|---|---|")
    for c in COLUMNS[2:-1]:
        u, v = a[c].to_numpy(float), b[c].to_numpy(float)
        both = np.isfinite(u) & np.isfinite(v)
        if not both.any():
            continue
        d = np.abs(u - v)[both]
        r = d / np.maximum(np.abs(u[both]), 1e-9)
        i = int(np.argmax(r))
        print(
            f"| {c} | {both.sum()} | {d.max():.3g} | {r.max():.2g} | {a['label'][both].iloc[i]} |"
        )


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        run(sys.argv[1])
