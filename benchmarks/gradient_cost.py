"""Cost of the full gradient against one forward solve, and against finite differences.

For N randomized 12-in-pipe cases (Section IV-B4 base case, random attitude and spin;
``benchmarks.workers.cases``) and n parameters (vmax, r1, utc, z0, yaw, q0, azimuth,
nu0 ...), all warm (compile excluded, reported separately), in one run:

* forward solve: ``tmjax.simulate`` at rtol 1e-8 (the production setting);
* forward sensitivities: ``tmjax.sensitivity(mode="forward")`` (rtol 1e-10, tangents
  error-controlled to 1e-7; every output at once, all n parameters);
* reverse mode: ``mode="reverse"`` (jax.jacrev through the checkpointed solver loop);
* central finite differences: 2n + 1 ``simulate`` runs at rtol 1e-12 (what matching the
  sensitivities' 1e-4 accuracy takes: at 1e-8 the difference quotients carry the solver's
  noise / h).

    python benchmarks/gradient_cost.py              # N = 8, n = 7
    python benchmarks/gradient_cost.py --smoke      # N = 4, n = 2 (CI)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import tmjax  # noqa: E402
from benchmarks.workers import cases as pipe_cases  # noqa: E402

WRT = ("vmax", "r1", "utc", "z0", "yaw", "q0", "azimuth")
OUTPUTS = ("max_speed", "range", "impact_speed", "max_height")


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def _fd_cases(cases, wrt):
    runs = []
    for c in cases:
        full = tmjax.cases.normalise_cases([c]).iloc[0].to_dict()
        runs.append(full)
        for w in wrt:
            if w == "azimuth":
                d = np.hypot(full["xtc0"], full["ytc0"])
                az = np.arctan2(-full["xtc0"], full["ytc0"])
                for s in (1, -1):
                    a = az + s * np.radians(1e-3)
                    runs.append({**full, "xtc0": -d * np.sin(a), "ytc0": d * np.cos(a)})
            else:
                h = 1e-4 * (abs(full[w]) or 1.0)
                runs += [{**full, w: full[w] + h}, {**full, w: full[w] - h}]
    return runs


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-cases", type=int, default=8)
    p.add_argument("--wrt", default=",".join(WRT))
    p.add_argument("--smoke", action="store_true", help="N = 4, two parameters")
    p.add_argument("--no-reverse", action="store_true", help="skip reverse mode (slow to compile)")
    a = p.parse_args(argv)
    if a.smoke:
        a.n_cases, a.wrt, a.no_reverse = 4, "vmax,z0", True
    wrt = tuple(a.wrt.split(","))
    cases = pipe_cases(a.n_cases, seed=11)
    fwd_set = tmjax.SolverSettings()  # rtol 1e-8
    fd_set = tmjax.SolverSettings(rtol=1e-12, atol=1e-12, dtmin=1e-15)
    rows = []

    def measure(name, fn, evaluations):
        cold, out = _timed(fn)
        warm, out = _timed(fn)
        rows.append((name, cold - warm, warm / a.n_cases, evaluations, out))
        print(f"{name:<32s} compile {cold - warm:7.1f} s   {warm / a.n_cases * 1e3:9.1f} ms/case", flush=True)
        return out

    measure("forward solve (rtol 1e-8)", lambda: tmjax.simulate(cases, settings=fwd_set, chunk_size=a.n_cases), 1)
    measure(f"forward sensitivities (n={len(wrt)})",
            lambda: tmjax.sensitivity(cases, outputs=OUTPUTS, wrt=wrt, chunk_size=a.n_cases), 1)
    if not a.no_reverse:
        measure(f"reverse mode (n={len(wrt)})",
                lambda: tmjax.sensitivity(cases, outputs=OUTPUTS, wrt=wrt, mode="reverse", chunk_size=a.n_cases), 1)
    fd_runs = _fd_cases(cases, wrt)
    measure(f"central FD, 2n+1 at rtol 1e-12", lambda: tmjax.simulate(fd_runs, settings=fd_set, chunk_size=64),
            2 * len(wrt) + 1)
    base = rows[0][2]
    print()
    print(f"| method (N = {a.n_cases} pipe12 cases, n = {len(wrt)} parameters) | compile [s] | per case [ms] | ratio to one forward solve |")
    print("|---|---:|---:|---:|")
    for name, compile_s, per_case, _, _ in rows:
        print(f"| {name} | {compile_s:.1f} | {per_case * 1e3:.1f} | {per_case / base:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
