"""Local parallelism: one process vs N worker processes for the same sweep (issue: batch jobs).

Runs the same randomized 12-in-pipe sweep (Section IV-B4 base case, random attitude and
rates) through ``tmjax.batch.run_sweep`` with 1 and with N worker processes, reports
trajectories per second for each and their ratio, and checks the results are identical.
Compile time is included (each worker compiles, or reads the persistent cache).

    python benchmarks/workers.py            # N = 2, 256 cases
    python benchmarks/workers.py --smoke    # 16 cases (CI)
"""

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from tmjax.batch import run_sweep


def cases(n, seed=0):
    rng = np.random.default_rng(seed)
    return [dict(missile="pipe12", yaw=float(rng.uniform(0, 360)), pitch=float(rng.uniform(-80, 80)),
                 roll=float(rng.uniform(0, 360)), q0=float(rng.uniform(-6, 6)), r0=float(rng.uniform(-6, 6)))
            for _ in range(n)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=256)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--chunk-size", type=int, default=32)
    p.add_argument("--smoke", action="store_true")
    a = p.parse_args(argv)
    n = 16 if a.smoke else a.n
    chunk = 4 if a.smoke else a.chunk_size
    cs = cases(n)
    rows = []
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in (1, a.workers):
            t = time.perf_counter()
            results[w] = run_sweep(cs, Path(tmp) / f"w{w}.parquet", chunk_size=chunk, workers=w, progress=False)
            dt = time.perf_counter() - t
            rows.append((w, dt, n / dt))
    same = np.array_equal(results[1]["max_speed"].to_numpy(), results[a.workers]["max_speed"].to_numpy())
    print("| workers | wall s | trajectories/s |\n|---|---|---|")
    for w, dt, rate in rows:
        print(f"| {w} | {dt:.1f} | {rate:.1f} |")
    print(f"\nratio {a.workers} workers / 1 process: {rows[1][2] / rows[0][2]:.2f}x; identical results: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
