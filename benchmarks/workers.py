"""Local parallelism on one machine: 1 process vs N worker processes vs N XLA host devices.

Runs the same randomized 12-in-pipe sweep (Section IV-B4 base case, random attitude and
rates) three ways and reports trajectories per second for each, relative to one process,
and checks every result equal to the one-process run (to the last bit, or prints the
largest difference):

* ``1 process``: ``tmjax.batch.run_sweep(..., workers=1)`` (vmapped chunks, one device).
* ``N workers``: ``run_sweep(..., workers=N)``: N spawned processes, one chunk at a time each.
* ``N XLA devices``: one process started with
  ``XLA_FLAGS=--xla_force_host_platform_device_count=N``; each group of N chunks runs as
  one ``jax.pmap`` (``--xla-impl pmap``, default) or one sharded ``jax.jit`` over a
  1-D device mesh (``--xla-impl jit``) of ``tmjax.simulate``'s queue program
  (``tmjax.api.case_queue_program``); each device runs a queue of ``--chunk-size`` cases.

Worker processes run the very same compiled program as one process, so their results must
be bit-identical (the exit status checks it); the XLA-device program is compiled
differently (pmap / sharded jit), so its differences are reported: they are at the
integration error with ``kink_steps`` (the default; rounding can flip a step-landing
decision), and more than XLA_TOLERANCE (1e-5) relative fails. The CPU column is the
user + system time of all processes involved: on a machine shared with other jobs the
wall times mostly measure the other jobs, while the CPU time shows the work each mode
adds (process start-up, import, compile).

Compile time is included in every wall time (each worker compiles, or reads the persistent
cache); the XLA-device run is timed twice: the whole subprocess (interpreter start, import,
compile, run; comparable with the worker pool, which also starts processes) and in-process
from the first compile (comparable with the one-process run, which runs in this process).

    python benchmarks/workers.py            # N = 2, 256 cases, chunk 32
    python benchmarks/workers.py --smoke    # 16 cases, chunk 8, 8 lanes (CI)

(or ``python -m benchmarks.workers ...`` from the repository root).
"""

import argparse
import json
import os
import resource
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

if __package__:  # python -m benchmarks.workers
    from . import _common as common
else:  # python benchmarks/workers.py: this directory is first on sys.path
    import _common as common

COMPARED = (
    "max_speed",
    "max_horizontal_speed",
    "max_height",
    "max_range",
    "range",
    "impact_speed",
    "impact_time",
    "steps",
    "status",
)


#: largest relative difference accepted between the XLA-device and the one-process results
XLA_TOLERANCE = 1e-5


def run_xla_devices(cs, chunk, ndev, impl="pmap", width=64):
    """Simulate ``cs`` over ``ndev`` XLA devices of this process; return (results, compile+run s).

    Needs ``XLA_FLAGS=--xla_force_host_platform_device_count=ndev`` set before JAX starts.
    Each device runs the queue program of ``tmjax.simulate`` (``tmjax.api.case_queue_program``:
    lanes refilled as trajectories end) on its own slice of ``chunk`` cases; ``jax.pmap``
    (or a sharded ``jax.jit`` of its vmap) runs the devices' queues at once.
    """
    import jax
    import jax.numpy as jnp
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from tmjax.api import OUTPUT_COLUMNS, case_groups, case_queue_program, queue_length
    from tmjax.cases import NUMERIC_FIELDS, normalise_cases
    from tmjax.solver.settings import STATUS_NAMES, SolverSettings, Status

    devices = jax.devices()[:ndev]
    if len(devices) != ndev:
        raise RuntimeError(
            f"{len(jax.devices())} XLA devices, need {ndev}: set XLA_FLAGS="
            f"--xla_force_host_platform_device_count={ndev} before JAX starts"
        )
    settings = SolverSettings(vector_width=width)
    queue = queue_length(settings)
    chunk = min(chunk, queue)
    t0 = time.perf_counter()
    frame = normalise_cases(cs)
    names = [k for k in OUTPUT_COLUMNS if k != "status"]
    results = {k: np.full(len(frame), np.nan) for k in names}
    status = np.full(len(frame), Status.INVALID, dtype=int)
    compiled = {}
    for group, rows in case_groups(frame):
        key = tuple(sorted(group.items()))
        if key not in compiled:
            run = case_queue_program(group, settings)
            if impl == "pmap":
                compiled[key] = jax.pmap(run, devices=devices)
            else:
                sharding = NamedSharding(Mesh(np.array(devices), ("d",)), PartitionSpec("d"))
                compiled[key] = jax.jit(
                    jax.vmap(run), in_shardings=sharding, out_shardings=sharding
                )
        numeric = {k: frame.loc[rows, k].to_numpy(float) for k in NUMERIC_FIELDS}
        for start in range(0, len(rows), chunk * ndev):
            # device d runs cases start + d*chunk .. start + (d+1)*chunk - 1 of the group
            batch = {k: np.zeros((ndev, queue)) for k in NUMERIC_FIELDS}
            n_valid = np.zeros(ndev, np.int32)
            for d in range(ndev):
                lo, hi = start + d * chunk, min(start + (d + 1) * chunk, len(rows))
                n_valid[d] = max(0, hi - lo)
                for k in NUMERIC_FIELDS:
                    v = numeric[k][lo:hi] if hi > lo else numeric[k][:1]
                    batch[k][d] = np.concatenate([v, np.repeat(v[-1:], queue - len(v))])
            out, _ = jax.device_get(compiled[key](batch, jnp.asarray(n_valid)))
            for d in range(ndev):
                lo, n = start + d * chunk, int(n_valid[d])
                for k in names:
                    results[k][rows[lo : lo + n]] = np.asarray(out[k])[d, :n]
                status[rows[lo : lo + n]] = np.asarray(out["status"])[d, :n]
    dt = time.perf_counter() - t0
    failed = status != Status.OK
    for k in names:
        if k not in ("steps", "rejected_steps"):
            results[k][failed] = np.nan
    df = pd.DataFrame(results)
    df["status"] = [STATUS_NAMES[int(s)] for s in status]
    return df, dt


def _xla_child(args):
    cs = common.pipe_cases(args.n)
    df, dt = run_xla_devices(
        cs, args.chunk_size, args.xla_devices, args.xla_impl, args.vector_width
    )
    df.to_parquet(args.xla_child)
    print(json.dumps({"in_process_s": dt}))
    return 0


def _compare(a: pd.DataFrame, b: pd.DataFrame) -> tuple[bool, float]:
    """(all compared columns identical, largest relative difference of the numeric outputs)."""
    same, worst = True, 0.0
    for c in COMPARED:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        if c in ("status", "steps"):  # labels and counts: equal or not
            same &= bool(np.array_equal(x, y))
            continue
        x, y = x.astype(float), y.astype(float)
        same &= bool(np.array_equal(x, y, equal_nan=True))
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            worst = max(
                worst, float(np.max(np.abs(x[ok] - y[ok]) / np.maximum(np.abs(x[ok]), 1e-300)))
            )
    return same, worst


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=256)
    p.add_argument("--workers", type=int, default=2, help="N: worker processes and XLA devices")
    p.add_argument("--chunk-size", type=int, default=1024)
    p.add_argument("--vector-width", type=int, default=64)
    p.add_argument(
        "--xla-impl",
        choices=["pmap", "jit"],
        default="pmap",
        help="how the N XLA host devices are used (default pmap)",
    )
    p.add_argument(
        "--modes",
        default="process,workers,xla",
        help="comma-separated: workers, xla (one process always runs, as the reference)",
    )
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--xla-child", help=argparse.SUPPRESS)  # internal: results path
    p.add_argument("--xla-devices", type=int, default=2, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.smoke:
        a.n, a.chunk_size, a.vector_width = 16, 8, 8
    if a.xla_child:
        return _xla_child(a)

    from tmjax.batch import run_sweep

    modes = a.modes.split(",")
    solver = dict(vector_width=a.vector_width)
    cs = common.pipe_cases(a.n)
    rows, results = [], {}

    def cpu():  # user + system CPU seconds of this process and its reaped children
        me, kids = (
            resource.getrusage(resource.RUSAGE_SELF),
            resource.getrusage(resource.RUSAGE_CHILDREN),
        )
        return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime

    with tempfile.TemporaryDirectory() as tmp:
        # one process always runs: the reference every mode is checked against
        t, c = time.perf_counter(), cpu()
        results["1 process"] = run_sweep(
            cs,
            Path(tmp) / "w1.parquet",
            chunk_size=a.chunk_size,
            workers=1,
            settings_kwargs=solver,
            progress=False,
        )
        rows.append(("1 process", time.perf_counter() - t, cpu() - c, ""))
        if "workers" in modes:
            t, c = time.perf_counter(), cpu()
            label = f"{a.workers} workers"
            results[label] = run_sweep(
                cs,
                Path(tmp) / "wN.parquet",
                chunk_size=a.chunk_size,
                workers=a.workers,
                settings_kwargs=solver,
                progress=False,
            )
            rows.append((label, time.perf_counter() - t, cpu() - c, ""))
        if "xla" in modes:
            label = f"{a.workers} XLA devices ({a.xla_impl})"
            path = Path(tmp) / "xla.parquet"
            env = {
                **os.environ,
                "XLA_FLAGS": (
                    os.environ.get("XLA_FLAGS", "")
                    + f" --xla_force_host_platform_device_count={a.workers}"
                ).strip(),
            }
            cmd = [
                *common.self_command(__file__, __package__),
                "--n",
                str(a.n),
                "--chunk-size",
                str(a.chunk_size),
                "--vector-width",
                str(a.vector_width),
                "--xla-impl",
                a.xla_impl,
                "--xla-devices",
                str(a.workers),
                "--xla-child",
                str(path),
            ]
            t, c = time.perf_counter(), cpu()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
            dt, dc = time.perf_counter() - t, cpu() - c
            if proc.returncode != 0:
                tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
                rows.append((label, float("nan"), dc, f"failed: {tail[:200]}"))
            else:
                inner = json.loads(proc.stdout.strip().splitlines()[-1])["in_process_s"]
                results[label] = pd.read_parquet(path)
                rows.append((label, dt, dc, f"in-process {inner:.1f} s ({a.n / inner:.1f} traj/s)"))
    ref = results["1 process"]
    base_rate = a.n / rows[0][1]
    bit_identical, worst_xla = True, 0.0
    print(
        f"{a.n} cases, chunk {a.chunk_size}, cpu_count {os.cpu_count()}, load average "
        f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}\n"
    )
    print(
        "| mode | wall s | trajectories/s | vs 1 process | CPU s (all processes) | "
        "identical to 1 process | max rel. diff | note |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for label, dt, dc, note in rows:
        same, worst = _compare(ref, results[label]) if label in results else (False, float("inf"))
        if "XLA" in label:
            worst_xla = max(worst_xla, worst)
        else:
            bit_identical &= same
        rate = a.n / dt
        print(
            f"| {label} | {dt:.1f} | {rate:.1f} | {rate / base_rate:.2f}x | {dc:.1f} | {same} | "
            f"{worst:.1e} | {note} |"
        )
    # worker processes run the very same compiled program: bit-identical by construction.
    # XLA devices run a differently compiled (pmap/sharded) program of the same algorithm:
    # its rounding differs, and rounding can flip an accept/reject or step-landing decision;
    # a tumbling pipe's step sequence is sensitive to that, so the outputs agree to the
    # integration error, not to rounding (measured 1.3e-6 on the smoke cases at rtol 1e-8;
    # the error against an rtol-1e-12 reference is up to ~1e-5 there, benchmarks/results/
    # throughput_1e-08.md). More than XLA_TOLERANCE would be a bug.
    print(f"\nidentical results: {bit_identical}")
    if "xla" in modes:
        print(f"XLA devices: max relative difference to 1 process {worst_xla:.1e}")
    return 0 if bit_identical and worst_xla <= XLA_TOLERANCE else 1


if __name__ == "__main__":
    raise SystemExit(main())
