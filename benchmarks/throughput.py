"""Throughput and accuracy: tmjax against SciPy and numba baselines with the same physics.

Cases: the 12-in pipe base case (report Section IV-B4) with random attitude and rates
(``benchmarks._common.pipe_cases``) and the car with random attitude. The baselines
(``benchmarks/baselines/``) integrate the same right-hand side (tested equal to
``SixDof.vector_field`` to 1e-12): SciPy ``solve_ivp`` (RK45, un-jitted NumPy rhs) and
an ``@njit`` Tsit5 with tmjax's step-size control, one thread and ``prange`` threads.
tmjax runs here with ``kink_steps=False``, the plain controller the baselines mirror, so
that the comparison is of implementations of one algorithm; what ``kink_steps`` (the
default) adds is measured by ``benchmarks/kink_steps.py``. Compile time and memory are
measured on the default program (with ``kink_steps``), the one users compile.

Measured in one run, on the same cases (prefixes of one seeded list) wherever N allows:
trajectories/s of tmjax ``simulate`` (vector widths, warm: compile excluded), SciPy
(on min(N, --scipy-n) cases; its rate does not depend on N), numba, tmjax one case at a
time; cold and warm compile times (subprocesses, empty / reused ``TMJAX_CACHE_DIR``);
peak RSS vs N (one subprocess per N); accuracy against tmjax at rtol = atol = 1e-12
(cross-checked by numba and SciPy DOP853 at 1e-12); accepted steps.

    python benchmarks/throughput.py                    # N = 1, 64, 1024, 4096, 16384
    python benchmarks/throughput.py --smoke            # tiny N, pipe only (CI), ~1.5 min
    python benchmarks/throughput.py --n 1,64,1024 --rtol 1e-8 --out /tmp/bench

(or ``python -m benchmarks.throughput ...`` from the repository root).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

if __package__:  # python -m benchmarks.throughput
    from . import _common as common
else:  # python benchmarks/throughput.py: this directory is first on sys.path
    import _common as common

OUTPUTS = ("max_speed", "range")
CASES = common.CASES


# ---------------------------------------------------------------------------------------
# subprocess children
# ---------------------------------------------------------------------------------------


def _child(a):
    import tmjax

    settings = tmjax.SolverSettings(
        rtol=a.rtol, atol=a.rtol, vector_width=a.child_chunk
    )  # default program (kink_steps)
    cs = CASES[a.missile](a.child_n)
    if a.child == "compile":
        import jax

        t = time.perf_counter()
        tmjax.simulate(cs, settings=settings, chunk_size=a.child_chunk)
        first = time.perf_counter() - t
        steady, _ = common.timed(
            lambda: tmjax.simulate(cs, settings=settings, chunk_size=a.child_chunk)
        )
        # the Python side of a cold first call: tracing and lowering the queue program
        import jax.numpy as jnp

        from tmjax.api import case_groups, case_queue_program, queue_length
        from tmjax.cases import NUMERIC_FIELDS, normalise_cases

        group = next(case_groups(normalise_cases(cs)))[0]
        specs = (
            {
                k: jax.ShapeDtypeStruct((queue_length(settings),), jnp.float64)
                for k in NUMERIC_FIELDS
            },
            jax.ShapeDtypeStruct((), jnp.int32),
        )
        t = time.perf_counter()
        jax.jit(case_queue_program(group, settings)).lower(*specs)
        lower = time.perf_counter() - t
        print(json.dumps(dict(first=first, steady=steady, trace_lower=lower)))
    elif a.child == "memory":
        tmjax.simulate(cs[: a.child_chunk], settings=settings, chunk_size=a.child_chunk)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t = time.perf_counter()
        tmjax.simulate(cs, settings=settings, chunk_size=a.child_chunk)
        dt = time.perf_counter() - t
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        print(json.dumps(dict(before_mb=before / 1024, peak_mb=peak / 1024, seconds=dt)))
    elif a.child == "numba-compile":
        t = time.perf_counter()
        bl = common.baselines()
        params, Y0, t_max = bl.initial_states(cs)
        prep = time.perf_counter() - t
        t = time.perf_counter()
        bl.solve_numba_batch(params, Y0, a.rtol, a.rtol, t_max)
        first = time.perf_counter() - t
        steady, _ = common.timed(lambda: bl.solve_numba_batch(params, Y0, a.rtol, a.rtol, t_max))
        print(json.dumps(dict(first=first, steady=steady, prep=prep)))


def _run_child(kind, env=None, **kw):
    cmd = [*common.self_command(__file__, __package__), "--child", kind]
    for k, v in kw.items():
        cmd += [f"--{k.replace('_', '-')}", str(v)]
    full_env = {**os.environ, **(env or {})}
    out = subprocess.run(cmd, capture_output=True, text=True, env=full_env, timeout=1800)
    if out.returncode != 0:
        raise RuntimeError(f"child {kind} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------
# measurements
# ---------------------------------------------------------------------------------------


def _rel_errors(values: dict, ref: dict, n: int, ok=None) -> dict:
    """Max and median of |x / ref - 1| over the first n cases (where ``ok``, if given)."""
    out = {}
    mask = np.ones(n, bool) if ok is None else np.asarray(ok[:n], bool)
    for k in OUTPUTS:
        e = np.abs(np.asarray(values[k][:n], float) / np.asarray(ref[k][:n], float) - 1.0)[mask]
        out[f"{k}_max"] = float(np.nanmax(e)) if e.size else float("nan")
        out[f"{k}_median"] = float(np.nanmedian(e)) if e.size else float("nan")
    out["failed"] = int(n - mask.sum())
    return out


def _one_at_a_time(cs, settings):
    """(jitted single-case program, list of per-case parameter dicts): no vmap, one call per
    case."""
    import jax
    import jax.numpy as jnp

    from tmjax.api import _case_outputs
    from tmjax.cases import GROUP_FIELDS, NUMERIC_FIELDS, normalise_cases

    frame = normalise_cases(cs)
    row = frame.iloc[0]
    group = {k: row[k] for k in GROUP_FIELDS}
    group["dof"] = int(group["dof"])
    group["default_mass"] = bool(np.isnan(row["mass"]))
    singles = [
        {k: jnp.asarray(float(frame.iloc[i][k])) for k in NUMERIC_FIELDS} for i in range(len(frame))
    ]
    return jax.jit(lambda p: _case_outputs(p, group, settings)), singles


def bench_missile(missile, a, log):
    import jax

    import tmjax

    bl = common.baselines()
    ns = sorted(a.n)
    n_max = max(ns)
    cs = CASES[missile](max(n_max, a.acc_n, a.scipy_n, a.single_n))
    # the plain controller (kink_steps off), which the baselines mirror; one per width
    by_width = {
        w: tmjax.SolverSettings(rtol=a.rtol, atol=a.atol, vector_width=w, kink_steps=False)
        for w in a.widths
    }
    res = dict(missile=missile, ns=ns, rates={}, cpu_rates={}, compile={}, contenders={})
    log(f"[{missile}] building {len(cs)} initial states")
    params, Y0, t_max = bl.initial_states(cs)

    # ---- tmjax vectorised: the queue engine, default threads (one per core) and 1 thread ---
    tm_out = {}
    res["lane_efficiency"] = {}
    for width in a.widths:
        sw = by_width[width]
        t = time.perf_counter()
        tmjax.simulate(cs[:width], settings=sw)
        res["compile"][f"tmjax first call, width {width} (s)"] = time.perf_counter() - t
        for n in ns:
            dt, df = common.timed(lambda n=n, sw=sw: tmjax.simulate(cs[:n], settings=sw))
            res["rates"][("tmjax", width, n)] = n / dt
            res["cpu_rates"][("tmjax", width, n)] = n / common.LAST_CPU[0]
            res["lane_efficiency"][(width, n)] = df.attrs["lane_efficiency"]
            log(
                f"[{missile}] tmjax width {width:4d} N {n:6d}: {n / dt:9.1f} traj/s, "
                f"lane efficiency {df.attrs['lane_efficiency']:.3f}"
            )
            if width == a.widths[0]:
                dt1, _ = common.timed(
                    lambda n=n, sw=sw: tmjax.simulate(cs[:n], settings=sw, threads=1)
                )
                res["rates"][("tmjax-t1", width, n)] = n / dt1
                log(f"[{missile}] tmjax width {width:4d} N {n:6d}, 1 thread: {n / dt1:9.1f} traj/s")
            if n == n_max:
                tm_out[width] = df
    # the default program (kink_steps on), the one users run: the headline contender
    default = tmjax.SolverSettings(rtol=a.rtol, atol=a.atol)
    tmjax.simulate(cs[:8], settings=default)
    for n in ns:
        dt, df = common.timed(lambda n=n: tmjax.simulate(cs[:n], settings=default))
        res["rates"][("tmjax-default", None, n)] = n / dt
        log(f"[{missile}] tmjax default settings (kink_steps) N {n:6d}: {n / dt:9.1f} traj/s")
        if n == n_max:
            default_df = df
    w0 = a.widths[0]
    settings = by_width[w0]
    tm_df = tm_out[w0]
    # neither the chunk size nor the thread count may change a bit
    other_chunk = 4 * w0 + 3
    rechunked = tmjax.simulate(cs[:n_max], settings=settings, chunk_size=other_chunk, threads=1)
    res["chunk_compare"] = (
        f"chunk {other_chunk} on 1 thread vs the default on {tmjax.api.default_threads()}"
    )
    res["chunk_identical"] = bool(
        all(
            np.array_equal(tm_df[k].to_numpy(), rechunked[k].to_numpy(), equal_nan=True)
            for k in tmjax.OUTPUT_COLUMNS
            if k != "status"
        )
    )
    if len(a.widths) > 1:
        x, y = tm_df["max_speed"].to_numpy(), tm_out[a.widths[1]]["max_speed"].to_numpy()
        res["width_max_rel_diff"] = float(np.max(np.abs(x / y - 1.0)))

    # ---- tmjax one case at a time: jax.jit of the per-case program, no vmap ---------------
    n1 = min(a.single_n, n_max)
    one, singles = _one_at_a_time(cs[:n1], settings)
    jax.block_until_ready(one(singles[0]))
    dt, outs1 = common.timed(lambda: [jax.device_get(one(p)) for p in singles])
    df1 = {k: np.array([float(o[k]) for o in outs1]) for k in (*OUTPUTS, "steps")}
    res["rates"][("tmjax-1", None, None)] = n1 / dt
    res["cpu_rates"][("tmjax-1", None, None)] = n1 / common.LAST_CPU[0]
    # unbatched code is compiled differently (tmjax.api._MIN_WIDTH): equal to rounding, not bits
    res["single_max_rel_diff"] = float(
        np.max(np.abs(df1["max_speed"] / tm_out[w0]["max_speed"].to_numpy()[:n1] - 1))
    )
    log(f"[{missile}] tmjax one at a time ({n1} cases): {n1 / dt:.1f} traj/s")

    # ---- SciPy -------------------------------------------------------------------------
    ns_sp = min(a.scipy_n, n_max)
    bl.solve_scipy(params, Y0[0], a.rtol, a.atol, t_max=t_max)  # warm-up (imports)
    t, c = time.perf_counter(), time.process_time()
    sp = [bl.solve_scipy(params, Y0[i], a.rtol, a.atol, t_max=t_max) for i in range(ns_sp)]
    dt = time.perf_counter() - t
    res["rates"][("scipy", None, None)] = ns_sp / dt
    res["cpu_rates"][("scipy", None, None)] = ns_sp / (time.process_time() - c)
    log(f"[{missile}] SciPy RK45 ({ns_sp} cases): {ns_sp / dt:.2f} traj/s")

    # ---- numba -------------------------------------------------------------------------
    t = time.perf_counter()
    bl.solve_numba_batch(params, Y0[:1], a.rtol, a.atol, t_max)
    res["compile"]["numba first call, 1 thread (s; on-disk cache)"] = time.perf_counter() - t
    t = time.perf_counter()
    bl.solve_numba_batch(params, Y0[:1], a.rtol, a.atol, t_max, parallel=True, threads=a.threads)
    res["compile"]["numba first call, prange (s; on-disk cache)"] = time.perf_counter() - t
    nb_out = None
    for n in ns:
        dt, out = common.timed(
            lambda n=n: bl.solve_numba_batch(params, Y0[:n], a.rtol, a.atol, t_max)
        )
        res["rates"][("numba-1", None, n)] = n / dt
        res["cpu_rates"][("numba-1", None, n)] = n / common.LAST_CPU[0]
        dtp, outp = common.timed(
            lambda n=n: bl.solve_numba_batch(
                params, Y0[:n], a.rtol, a.atol, t_max, parallel=True, threads=a.threads
            )
        )
        res["rates"][("numba-p", None, n)] = n / dtp
        log(
            f"[{missile}] numba N {n:6d}: 1 thread {n / dt:9.1f}, "
            f"{a.threads} threads {n / dtp:9.1f} traj/s"
        )
        if n == n_max:
            nb_out = out
            res["numba_parallel_identical"] = bool(np.array_equal(out, outp))

    # ---- accuracy ----------------------------------------------------------------------
    n_acc = min(a.acc_n, n_max)
    # dtmin 1e-12 s: at rtol 1e-12 a step across the r = r1 jump of w must shrink to
    # ~1e-11 s, below the default dtmin (1e-9 s), so ~5 % of the cases would end "step_size"
    tight = tmjax.SolverSettings(rtol=1e-12, atol=1e-12, dtmin=1e-12, kink_steps=False)
    log(f"[{missile}] reference: tmjax at 1e-12 on {n_acc} cases")
    t = time.perf_counter()
    ref_df = tmjax.simulate(cs[:n_acc], settings=tight, chunk_size=min(64, max(n_acc, 4)))
    res["reference_seconds"] = time.perf_counter() - t
    ref = {k: ref_df[k].to_numpy() for k in OUTPUTS}
    nbr = bl.solve_numba_batch(params, Y0[:n_acc], 1e-12, 1e-12, t_max, dtmin=1e-12)
    nbr_d = {k: nbr[:, bl.NUMBA_FIELDS.index(k)] for k in OUTPUTS}
    n_x = min(a.cross_n, n_acc)
    spx = [
        bl.solve_scipy(params, Y0[i], 1e-12, 1e-12, method="DOP853", t_max=t_max)
        for i in range(n_x)
    ]
    res["reference_not_ok"] = int((ref_df["status"] != "ok").sum())
    res["cross"] = {
        f"numba Tsit5 1e-12 ({n_acc} cases)": _rel_errors(
            nbr_d, ref, n_acc, ok=nbr[:, bl.NUMBA_FIELDS.index("status")] == bl.OK
        ),
        f"SciPy DOP853 1e-12 ({n_x} cases)": _rel_errors(
            {k: [s[k] for s in spx] for k in OUTPUTS},
            ref,
            n_x,
            ok=[s["status"] == "ok" for s in spx],
        ),
    }
    col = bl.NUMBA_FIELDS.index
    contenders = {
        "tmjax (vectorised)": (
            min(n_acc, n_max),
            {k: tm_df[k].to_numpy() for k in OUTPUTS},
            tm_df["steps"].to_numpy(),
        ),
        "tmjax (default settings, kink_steps)": (
            min(n_acc, n_max),
            {k: default_df[k].to_numpy() for k in OUTPUTS},
            default_df["steps"].to_numpy(),
        ),
        "tmjax (one at a time)": (min(n_acc, n1), {k: df1[k] for k in OUTPUTS}, df1["steps"]),
        "SciPy RK45": (
            min(n_acc, ns_sp),
            {k: [s[k] for s in sp] for k in OUTPUTS},
            np.array([s["steps"] for s in sp]),
        ),
        "numba Tsit5": (
            min(n_acc, n_max),
            {k: nb_out[:, col(k)] for k in OUTPUTS},
            nb_out[:, col("steps")],
        ),
    }
    for name, (n, vals, steps) in contenders.items():
        res["contenders"][name] = dict(
            cases=n,
            **_rel_errors(vals, ref, n),
            steps_mean=float(np.mean(steps)),
            steps_max=int(np.max(steps)),
            steps_cases=len(steps),
        )
    res["contenders"]["reference tmjax 1e-12"] = dict(
        cases=n_acc,
        steps_mean=float(ref_df["steps"].mean()),
        steps_max=int(ref_df["steps"].max()),
        steps_cases=n_acc,
    )
    status = dict(
        tmjax=int((tm_df["status"] != "ok").sum()),
        numba=int((nb_out[:, col("status")] != bl.OK).sum()),
        scipy=sum(s["status"] != "ok" for s in sp),
    )
    res["not_ok"] = status
    return res


def bench_compile_memory(a, log):
    out = {}
    chunk = a.widths[0]
    with tempfile.TemporaryDirectory() as cache:
        env = {"TMJAX_CACHE_DIR": cache}
        log("compile: cold (empty TMJAX_CACHE_DIR)")
        out["cold"] = _run_child(
            "compile", env, missile="pipe12", child_n=4, child_chunk=chunk, rtol=a.rtol
        )
        log("compile: warm (same cache dir, new process)")
        out["warm"] = _run_child(
            "compile", env, missile="pipe12", child_n=4, child_chunk=chunk, rtol=a.rtol
        )
    if not a.smoke:
        with tempfile.TemporaryDirectory() as cache:
            log("numba: cold compile (empty NUMBA_CACHE_DIR)")
            out["numba_cold"] = _run_child(
                "numba-compile",
                {"NUMBA_CACHE_DIR": cache},
                missile="pipe12",
                child_n=4,
                child_chunk=chunk,
                rtol=a.rtol,
            )
    out["memory"] = {}
    for n in [max(a.n)] if a.smoke else sorted(a.n):
        log(f"memory: N {n}")
        out["memory"][n] = _run_child(
            "memory", missile="pipe12", child_n=n, child_chunk=chunk, rtol=a.rtol
        )
    return out


# ---------------------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------------------


def report(results, cm, a, machine):
    lines, rows = [], []
    m = machine
    lines += [
        "# tmjax throughput vs SciPy and numba (same physics)",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}, JAX {m['jax']}, "
        f"NumPy {m['numpy']}, "
        f"numba {m['numba']}, SciPy {m['scipy']}; {m['platform']}; {m['date']}.",
        f"Load average (1, 5, 15 min) at the start {m['load_start']}, at the end {m['load_end']} "
        "(the machine is shared: a load above the core count means the benchmark did not have "
        "the cores to itself).",
        f"Tolerances rtol = {a.rtol:g}, atol = {a.atol:g}; float64; dtmax 0.05 s; "
        "warm (compile excluded). "
        "Each rate is the best of up to 5 repetitions (>= 1 s in all, or one run); "
        "timings on a shared machine are noisy; ratios are measured in the same run.",
        "",
    ]
    for res in results:
        ms = res["missile"]
        r = res["rates"]
        sp = r[("scipy", None, None)]
        one = r[("tmjax-1", None, None)]
        lines += [f"## {ms}: trajectories per second", ""]
        hdr = (
            ["N", "tmjax default settings"]
            + [f"tmjax width {c}" for c in a.widths]
            + [
                f"tmjax width {a.widths[0]}, 1 thread",
                "tmjax best",
                f"SciPy RK45 (on min(N, {a.scipy_n}))",
                "numba 1 thread",
                f"numba {a.threads} threads",
                f"tmjax one at a time (on {min(a.single_n, max(res['ns']))})",
                "tmjax/SciPy",
                "tmjax/numba-1",
                f"tmjax/numba-{a.threads}",
                "tmjax vec/one-at-a-time",
            ]
        )
        lines += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
        for n in res["ns"]:
            tm = [r[("tmjax", c, n)] for c in a.widths]
            best = max(tm)
            n1, npar = r[("numba-1", None, n)], r[("numba-p", None, n)]
            vals = [
                n,
                r[("tmjax-default", None, n)],
                *tm,
                r[("tmjax-t1", a.widths[0], n)],
                best,
                sp,
                n1,
                npar,
                one,
                best / sp,
                best / n1,
                best / npar,
                best / one,
            ]
            lines.append("| " + " | ".join(common.fmt(v) for v in vals) + " |")
            for name, v in zip(hdr[1:], vals[1:], strict=True):
                rows.append(
                    dict(
                        section="throughput",
                        missile=ms,
                        contender=name,
                        n=n,
                        metric="traj/s" if "/" not in name else "ratio",
                        value=v,
                    )
                )
        cr = res["cpu_rates"]
        chdr = (
            ["N"]
            + [f"tmjax width {c}" for c in a.widths]
            + [
                "SciPy RK45",
                "numba 1 thread",
                "tmjax one at a time",
                "tmjax/SciPy",
                "tmjax/numba-1",
                "tmjax vec/one-at-a-time",
            ]
        )
        lines += [
            "",
            f"### {ms}: trajectories per CPU-second (this process, all threads; waiting for a core "
            "on the shared machine is not counted)",
            "",
            "| " + " | ".join(chdr) + " |",
            "|" + "---|" * len(chdr),
        ]
        for n in res["ns"]:
            tm = [cr[("tmjax", c, n)] for c in a.widths]
            best = max(tm)
            csp, cn1, cone = (
                cr[("scipy", None, None)],
                cr[("numba-1", None, n)],
                cr[("tmjax-1", None, None)],
            )
            vals = [n, *tm, csp, cn1, cone, best / csp, best / cn1, best / cone]
            lines.append("| " + " | ".join(common.fmt(v) for v in vals) + " |")
            for name, v in zip(chdr[1:], vals[1:], strict=True):
                rows.append(
                    dict(
                        section="throughput-cpu",
                        missile=ms,
                        contender=name,
                        n=n,
                        metric="traj/cpu-s" if "/" not in name else "ratio",
                        value=v,
                    )
                )
        lines += [
            "",
            "SciPy and tmjax-one-at-a-time rates are measured once on their first cases "
            "(per-trajectory cost does not depend on N) and repeated in every row. "
            "tmjax one at a time = `jax.jit` of the "
            f"per-case program (`tmjax.api._case_outputs`, no vmap), one call per case. "
            f"{res.get('chunk_compare', 'Chunk sizes')} give bit-identical outputs: "
            f"{res.get('chunk_identical', '-')}; "
            f"vector widths {a.widths}: max relative difference of max_speed "
            f"{common.fmt(res.get('width_max_rel_diff'))} "
            f"(another width is another compiled program); one at a time vs "
            "vectorised, max relative difference of max_speed: "
            f"{common.fmt(res.get('single_max_rel_diff'))}; numba prange results "
            f"identical to 1 thread: {res.get('numba_parallel_identical', '-')}. "
            f"Cases not ending in an impact: {res['not_ok']}. "
            "tmjax runs the queue engine (lanes refilled as trajectories end) on one thread per "
            "core; '1 thread' is the same program on one thread. The width columns and the ratios "
            "use the plain controller (kink_steps off) that the baselines implement; "
            "'default settings' is what users run (kink_steps on, width 64), with its accuracy in "
            "the table below.",
            "",
            f"### {ms}: lane efficiency (attempted steps / (lanes x loop iterations))",
            "",
            "| N | " + " | ".join(f"width {c}" for c in a.widths) + " |",
            "|---|" + "---|" * len(a.widths),
            *[
                f"| {n} | "
                + " | ".join(common.fmt(res["lane_efficiency"][(c, n)]) for c in a.widths)
                + " |"
                for n in res["ns"]
            ],
            "",
            f"### {ms}: accuracy against tmjax at rtol = atol = 1e-12 (relative errors), "
            "accepted steps",
            "",
            "| contender | cases | max_speed max | max_speed median | range max | range median | "
            "steps mean | steps max |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, c in res["contenders"].items():
            vals = [
                c.get("cases"),
                c.get("max_speed_max"),
                c.get("max_speed_median"),
                c.get("range_max"),
                c.get("range_median"),
                c.get("steps_mean"),
                c.get("steps_max"),
            ]
            lines.append(f"| {name} | " + " | ".join(common.fmt(v) for v in vals) + " |")
            for k, v in c.items():
                rows.append(
                    dict(
                        section="accuracy",
                        missile=ms,
                        contender=name,
                        n=c.get("cases"),
                        metric=k,
                        value=v,
                    )
                )
        lines += ["", "Cross-check of the reference (same cases):", ""]
        for name, c in res["cross"].items():
            fail = (
                f"; {c['failed']} case(s) did not end in an impact and are excluded"
                if c["failed"]
                else ""
            )
            lines.append(
                f"- {name}: max_speed max {common.fmt(c['max_speed_max'])}, "
                f"range max {common.fmt(c['range_max'])}{fail}"
            )
            for k, v in c.items():
                rows.append(
                    dict(section="cross-check", missile=ms, contender=name, n="", metric=k, value=v)
                )
        lines += [
            "",
            f"Reference run time: {res['reference_seconds']:.1f} s "
            f"({res['reference_not_ok']} reference cases not ok). "
            "First calls (compile or cache load): "
            + "; ".join(f"{k} {v:.1f}" for k, v in res["compile"].items()),
            "",
        ]
        for k, v in res["compile"].items():
            rows.append(dict(section="compile", missile=ms, contender=k, n="", metric="s", value=v))
    if cm:
        nan = float("nan")
        c, w = cm["cold"], cm["warm"]
        nc = cm.get("numba_cold", dict(first=nan, steady=nan))
        lines += [
            "## Compile time (pipe12, 4 cases, subprocesses)",
            "",
            "| | first simulate call s | steady call s | compile ≈ first - steady s | "
            "of which tracing + lowering s |",
            "|---|---|---|---|---|",
            f"| tmjax, cold (empty TMJAX_CACHE_DIR) | {c['first']:.2f} | {c['steady']:.3f} | "
            f"{c['first'] - c['steady']:.2f} | {c['trace_lower']:.2f} |",
            f"| tmjax, warm (persistent cache) | {w['first']:.2f} | {w['steady']:.3f} | "
            f"{w['first'] - w['steady']:.2f} | {w['trace_lower']:.2f} |",
            *(
                [
                    f"| numba, cold (empty NUMBA_CACHE_DIR) | {nc['first']:.2f} | "
                    f"{nc['steady']:.4f} | {nc['first'] - nc['steady']:.2f} | - |"
                ]
                if "numba_cold" in cm
                else []
            ),
            "",
            f"## Peak memory of tmjax vs N (pipe12, width {a.widths[0]}, one subprocess per N)",
            "",
            "| N | peak RSS after compile MB | peak RSS after the run MB | run s |",
            "|---|---|---|---|",
        ]
        for key, d in [("cold", c), ("warm", w), ("numba_cold", nc)][
            : 3 if "numba_cold" in cm else 2
        ]:
            for k, v in d.items():
                rows.append(
                    dict(section="compile", missile="pipe12", contender=key, n=4, metric=k, value=v)
                )
        for n, d in cm["memory"].items():
            lines.append(
                f"| {n} | {d['before_mb']:.0f} | {d['peak_mb']:.0f} | {d['seconds']:.1f} |"
            )
            for k, v in d.items():
                rows.append(
                    dict(
                        section="memory",
                        missile="pipe12",
                        contender="tmjax",
                        n=n,
                        metric=k,
                        value=v,
                    )
                )
        lines.append("")
    return "\n".join(lines), rows


def targets(results, cm, a, rows):
    """The targets of the throughput issue (solver core and lane refill), measured here."""
    lines = [
        "",
        f"## Targets (rtol {a.rtol:g})",
        "",
        "| target | measured | met |",
        "|---|---|---|",
    ]

    def add(name, value, ok, text, missile="pipe12"):
        lines.append(f"| {name} | {text} | {'yes' if ok else 'no'} |")
        rows.append(
            dict(
                section="targets",
                missile=missile,
                contender=name,
                n="",
                metric="value",
                value=value,
            )
        )

    for res in results:
        ms, r = res["missile"], res["rates"]
        n_t = 4096 if 4096 in res["ns"] else max(res["ns"])
        best = max(r[("tmjax", c, n_t)] for c in a.widths)
        dflt = r[("tmjax-default", None, n_t)]
        n1, npar, sp = (
            r[("numba-1", None, n_t)],
            r[("numba-p", None, n_t)],
            r[("scipy", None, None)],
        )
        add(
            f"{ms}: simulate (default settings) >= 1.0x numba on {a.threads} threads "
            f"(N = {n_t}, wall)",
            dflt / npar,
            dflt / npar >= 1.0,
            f"{dflt / npar:.2f}x ({dflt:.0f} vs {npar:.0f} traj/s); vs numba 1 thread "
            f"{dflt / n1:.2f}x; vs SciPy {dflt / sp:.0f}x",
            ms,
        )
        add(
            f"{ms}: simulate, same controller as numba (kink_steps off) >= 1.0x numba on "
            f"{a.threads} threads",
            best / npar,
            best / npar >= 1.0,
            f"{best / npar:.2f}x ({best:.0f} vs {npar:.0f} traj/s); vs numba 1 "
            f"thread {best / n1:.2f}x; vs SciPy {best / sp:.0f}x",
            ms,
        )
        effs = {(c, n): v for (c, n), v in res["lane_efficiency"].items() if n >= 4 * c}
        if effs:
            worst = min(effs, key=effs.get)
            add(
                f"{ms}: lane efficiency >= 0.95 at every N >= 4 x width",
                effs[worst],
                effs[worst] >= 0.95,
                f"lowest {effs[worst]:.3f} (width {worst[0]}, N {worst[1]}); "
                + ", ".join(f"w{c}/N{n} {v:.3f}" for (c, n), v in sorted(effs.items())),
                ms,
            )
    if cm:
        cold = cm["cold"]["first"] - cm["cold"]["steady"]
        warm = cm["warm"]["first"] - cm["warm"]["steady"]
        add("cold start (first call, empty cache) <= 15 s", cold, cold <= 15, f"{cold:.1f} s")
        add(
            "warm start (stored program + persistent cache) <= 3 s",
            warm,
            warm <= 3,
            f"{warm:.1f} s",
        )
        mem = cm["memory"]
        big = sorted(mem)
        if len(big) >= 2:
            growth = mem[big[-1]]["peak_mb"] - mem[big[0]]["peak_mb"]
            add(
                f"peak memory flat in N (N {big[0]} -> {big[-1]})",
                growth,
                growth <= 50,
                f"{mem[big[0]]['peak_mb']:.0f} -> {mem[big[-1]]['peak_mb']:.0f} MB "
                f"({growth:+.0f} MB)",
            )
    acc = results[0]["contenders"]
    errs = {k: v.get("max_speed_median") for k, v in acc.items() if "reference" not in k}
    lines += [
        "",
        "Accuracy at the benchmark tolerance (median relative error of max_speed against the "
        "reference): " + ", ".join(f"{k} {common.fmt(v)}" for k, v in errs.items()) + ".",
        "",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--n", type=lambda s: [int(x) for x in s.split(",")], default=[1, 64, 1024, 4096, 16384]
    )
    p.add_argument(
        "--car-max-n", type=int, default=4096, help="largest N for the car (0: skip the car)"
    )
    p.add_argument(
        "--widths",
        type=lambda s: [int(x) for x in s.split(",")],
        default=[64, 128],
        help="SolverSettings.vector_width values (the first is the one the ratios use)",
    )
    p.add_argument("--rtol", type=float, default=1e-6)
    p.add_argument("--atol", type=float, default=None, help="default: rtol")
    p.add_argument("--threads", type=int, default=2, help="numba prange threads")
    p.add_argument("--scipy-n", type=int, default=32)
    p.add_argument("--single-n", type=int, default=32)
    p.add_argument("--acc-n", type=int, default=256, help="cases in the accuracy comparison")
    p.add_argument(
        "--cross-n", type=int, default=4, help="cases of the SciPy DOP853 1e-12 cross-check"
    )
    p.add_argument(
        "--no-subprocess", action="store_true", help="skip compile-time and memory subprocesses"
    )
    p.add_argument("--out", type=Path, default=common.RESULTS)
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    p.add_argument("--missile", default="pipe12", help=argparse.SUPPRESS)
    p.add_argument("--child-n", type=int, default=4, help=argparse.SUPPRESS)
    p.add_argument("--child-chunk", type=int, default=64, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        _child(a)
        return 0
    a.atol = a.rtol if a.atol is None else a.atol
    if a.smoke:
        a.n, a.widths, a.scipy_n, a.single_n, a.acc_n, a.cross_n = [1, 16], [8], 2, 2, 4, 1
        a.car_max_n = 0  # the car runs the same code; skipped to keep CI under 2 minutes
    t0 = time.perf_counter()
    log = common.stderr_log()
    machine = common.machine()
    results = [bench_missile("pipe12", a, log)]
    if a.car_max_n > 0:
        car_args = argparse.Namespace(**vars(a))
        car_args.n = [n for n in a.n if n <= a.car_max_n] or [min(a.n)]
        results.append(bench_missile("car", car_args, log))
    cm = None if a.no_subprocess else bench_compile_memory(a, log)
    machine["load_end"] = common.load_average()
    md, rows = report(results, cm, a, machine)
    md += targets(results, cm, a, rows)
    md += f"\nTotal benchmark wall time {time.perf_counter() - t0:.0f} s.\n"
    common.write_text(a.out / "throughput.md", md)
    common.write_csv(
        a.out / "throughput.csv",
        rows,
        fieldnames=["section", "missile", "contender", "n", "metric", "value"],
    )
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
