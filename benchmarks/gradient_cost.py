"""Cost of the full gradient in forward-solve units, with compile time and peak memory.

For N randomized 12-in-pipe cases (Section IV-B4 base case, random attitude and spin;
``benchmarks.workers.cases``) and N random cars, and n parameters (vmax, r1, utc, z0,
yaw, q0, azimuth), every contender in its own fresh process (so that its compile is cold,
``TMJAX_CACHE_DIR=off``, and its peak resident memory is its own), all measured in one run:

* forward solve: ``tmjax.simulate`` at rtol 1e-8 (the production setting) on the same N
  cases, and on ``--fill`` cases (default 256: simulate's lanes full, its throughput per
  trajectory); the cost unit is the per-case wall time of the same-N run ("same N") and
  of the filled run ("filled");
* forward sensitivities: ``tmjax.sensitivity(mode="forward")`` at its defaults (rtol
  1e-10, tangents error-controlled to 1e-7; every output at once, all n parameters);
* reverse mode: ``mode="reverse"`` (jax.jacrev through the checkpointed solver loop);
* central finite differences: 2n + 1 ``simulate`` runs at rtol 1e-12 (what matching the
  sensitivities' 1e-4 accuracy takes: at 1e-8 the difference quotients carry the solver's
  noise / h).

Per contender: compile [s] (first call minus second call), warm wall time per case, the
ratio to one forward solve (both units) and the process's peak RSS. The load average of
the machine is printed with the results (timings on a shared machine are noisy).

    python benchmarks/gradient_cost.py                 # N = 8 per missile, n = 7
    python benchmarks/gradient_cost.py --smoke         # N = 2 pipes, n = 2, no reverse (CI)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

WRT = ("vmax", "r1", "utc", "z0", "yaw", "q0", "azimuth")
OUTPUTS = ("max_speed", "range", "impact_speed", "max_height")


def _cases(missile, n, seed=11):
    import numpy as np

    from benchmarks.workers import cases as pipe_cases

    if missile == "pipe12":
        return pipe_cases(n, seed=seed)
    rng = np.random.default_rng(seed)
    return [dict(missile="car", yaw=float(rng.uniform(0, 360)), pitch=float(rng.uniform(-20, 20)),
                 u0=0.0, w0=0.0, q0=float(rng.uniform(-1, 1))) for _ in range(n)]


def _fd_cases(cases, wrt):
    import numpy as np

    import tmjax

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


def worker(name, missile, n, wrt, fill):
    """Run one contender twice in this process; print a JSON line with its timings."""
    import tmjax

    cases = _cases(missile, n)
    fwd = tmjax.SolverSettings()  # rtol 1e-8
    fd = tmjax.SolverSettings(rtol=1e-12, atol=1e-12, dtmin=1e-15)
    runs = {
        "forward": lambda: tmjax.simulate(cases, settings=fwd),
        "forward_filled": lambda: tmjax.simulate(_cases(missile, fill, seed=12), settings=fwd),
        "sensitivity": lambda: tmjax.sensitivity(cases, outputs=OUTPUTS, wrt=wrt, chunk_size=n),
        "reverse": lambda: tmjax.sensitivity(cases, outputs=OUTPUTS, wrt=wrt, mode="reverse", chunk_size=n),
        "fd": lambda: tmjax.simulate(_fd_cases(cases, wrt), settings=fd),
    }
    per = {"forward_filled": fill}.get(name, n)
    t0 = time.perf_counter()
    out = runs[name]()
    t1 = time.perf_counter()
    out = runs[name]()
    t2 = time.perf_counter()
    steps = out["steps"].mean() if "steps" in out else float("nan")
    print(json.dumps(dict(cold=t1 - t0, warm=t2 - t1, per_case=(t2 - t1) / per, steps=float(steps),
                          ok=bool((out["status"] == "ok").all()))), flush=True)


def _spawn_rss(name, missile, n, wrt, fill):
    """(result, peak RSS [GB]) of one contender in a fresh process."""
    env = {**os.environ, "TMJAX_CACHE_DIR": "off", "TF_CPP_MIN_LOG_LEVEL": "3"}
    cmd = [sys.executable, __file__, "--worker", name, "--missile", missile, "--n-cases", str(n),
           "--wrt", ",".join(wrt), "--fill", str(fill)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    out = proc.stdout.read()
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    if status != 0:
        raise RuntimeError(f"{name} ({missile}) failed:\n{err[-3000:]}")
    rss_kb = usage.ru_maxrss if sys.platform != "darwin" else usage.ru_maxrss / 1024
    return json.loads(out.strip().splitlines()[-1]), rss_kb / 1024**2


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-cases", type=int, default=8, help="cases per missile")
    p.add_argument("--missile", default="pipe12,car")
    p.add_argument("--wrt", default=",".join(WRT))
    p.add_argument("--fill", type=int, default=256, help="cases of the filled-lanes forward solve")
    p.add_argument("--smoke", action="store_true", help="N = 2 pipes, two parameters, no reverse")
    p.add_argument("--no-reverse", action="store_true", help="skip reverse mode (slow to compile)")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    wrt = tuple(a.wrt.split(","))
    if a.worker:
        worker(a.worker, a.missile, a.n_cases, wrt, a.fill)
        return 0
    if a.smoke:
        a.n_cases, a.missile, a.no_reverse, a.fill = 2, "pipe12", True, 64
        wrt = ("vmax", "z0")
    names = ["forward", "forward_filled", "sensitivity"] + ([] if a.no_reverse else ["reverse"]) + ["fd"]
    labels = {"forward": "forward solve, same N (rtol 1e-8)", "forward_filled": f"forward solve, {a.fill} cases (lanes full)",
              "sensitivity": f"forward sensitivities (n = {len(wrt)})", "reverse": f"reverse mode (n = {len(wrt)})",
              "fd": f"central FD, 2n+1 = {2 * len(wrt) + 1} at rtol 1e-12"}
    loads = [os.getloadavg()[0]]
    lines = []
    for missile in a.missile.split(","):
        res = {}
        for name in names:
            res[name] = _spawn_rss(name, missile, a.n_cases, wrt, a.fill)
            r, rss = res[name]
            loads.append(os.getloadavg()[0])
            print(f"{missile:7s} {labels[name]:<42s} compile {r['cold'] - r['warm']:6.1f} s  {r['per_case'] * 1e3:8.1f} ms/case"
                  f"  peak {rss:.2f} GB  steps {r['steps']:.0f}  ok {r['ok']}", flush=True)
        same, filled = res["forward"][0]["per_case"], res["forward_filled"][0]["per_case"]
        for name in names:
            r, rss = res[name]
            lines.append(f"| {missile} | {labels[name]} | {r['cold'] - r['warm']:.1f} | {r['per_case'] * 1e3:.1f} | "
                         f"{r['per_case'] / same:.2f} | {r['per_case'] / filled:.2f} | {rss:.2f} |")
    print()
    print(f"N = {a.n_cases} cases per missile, n = {len(wrt)} parameters ({','.join(wrt)}); "
          f"load average (1 min) {min(loads):.1f}-{max(loads):.1f} during the run")
    print()
    print("| missile | method | compile [s] | warm per case [ms] | forward solves (same N) | forward solves (filled) | peak RSS [GB] |")
    print("|---|---|---:|---:|---:|---:|---:|")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
