"""Command line: ``tmjax sweep | sensitivity | worst-case | validate | plot`` (``tmjax COMMAND --help``).

Exit codes: 0 success; 2 bad input (one-line reason on stderr); 1 any other failure.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path


def _cmd_sweep(args) -> int:
    from .sweep import expand_spec, load_spec, spec_hash

    for name in ("chunk_size", "workers"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"--{name.replace('_', '-')} {value}: must be an integer >= 1")
    spec = load_spec(args.spec)
    cases = expand_spec(spec)
    solver = dict(spec.get("solver", {}))
    from .solve import SolverSettings

    SolverSettings(**solver)  # validate before any compute
    out = Path(args.output or spec.get("output", {}).get("path", f"out/{Path(args.spec).stem}.parquet"))
    out.parent.mkdir(parents=True, exist_ok=True)
    from .batch import run_sweep

    result = run_sweep(
        cases, out, settings_kwargs=solver, chunk_size=args.chunk_size, workers=args.workers,
        resume=args.resume, scheduler=args.scheduler,
        metadata={"spec": str(args.spec), "spec_name": spec.get("name", Path(args.spec).stem),
                  "spec_sha256_16": spec_hash(args.spec)},
        progress=not args.quiet, fmt="csv" if args.csv else "parquet",
    )
    if args.histories:
        from .batch import write_histories

        idx = [int(i) for i in args.histories.split(",")]
        print(f"time histories -> {write_histories(cases, idx, out, settings_kwargs=solver)}")
    counts = Counter(result["status"])
    print(f"{len(result)} cases -> {out}; status: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    if args.show:
        cols = ["case_index", "missile", "vmax", "max_speed", "range", "max_height", "status"]
        print(result[[c for c in cols if c in result]].to_string(index=False))
    return 0


def _cmd_sensitivity(args) -> int:
    from .sensitivity import sensitivity
    from .sweep import expand_spec, load_spec

    cases = expand_spec(load_spec(args.spec))
    df = sensitivity(cases, outputs=tuple(args.outputs.split(",")), wrt=tuple(args.wrt.split(",")))
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    (df.to_csv(out, index=False) if out.suffix == ".csv" else df.to_parquet(out, index=False))
    print(f"{len(df)} cases -> {out}")
    return 0


def _cmd_worst_case(args) -> int:
    from .worst_case import grid_search, load_worst_case_spec, worst_case

    spec = load_worst_case_spec(args.spec)  # validated before any compute
    result = worst_case(spec, progress=not args.quiet)
    out = Path(args.output or f"out/{Path(args.spec).stem}")
    out.mkdir(parents=True, exist_ok=True)
    result.history.to_csv(out / "history.csv", index=False)
    result.starts.to_csv(out / "starts.csv", index=False)
    result.sensitivities.to_csv(out / "sensitivities.csv", index=False)
    result.outputs.to_csv(out / "best_case.csv", index=False)
    print(f"worst case: {result.summary()}")
    print(f"  best case, history, starts, sensitivities -> {out}/")
    if args.grid:
        df, best, n = grid_search(spec, progress=not args.quiet)
        df.to_csv(out / "grid.csv", index=False)
        verdict = "at least as bad" if result.best_value >= best["objective"] else "LESS bad"
        print(f"  grid: best {spec.objective} = {best['objective']:.6g} {result.unit} over {n} trajectories; "
              f"search: {result.best_value:.6g} with {result.trajectories} ({verdict}, "
              f"{n / result.trajectories:.1f}x fewer trajectories)")
    return 0


def _cmd_validate(args) -> int:
    from .validate import TABLES, run_validation, summarise, write_validation

    tables = args.tables.split(",") if args.tables else TABLES
    comparison = run_validation(tables)
    write_validation(Path(args.output), comparison)
    print(summarise(comparison).to_string(index=False))
    print(f"written: {Path(args.output) / 'report_comparison.md'} (and .csv)")
    return 0


def _cmd_plot(args) -> int:
    from . import plots

    if args.what == "wind":
        for p in plots.wind_figures(args.output):
            print(p)
        return 0
    if args.what == "car-sample":
        from .api import trajectory
        from .units import FOOT, MPH

        case = dict(missile="car", z0=131.23 * FOOT, u0=0.0, w0=0.0, yaw=90.0, vmax=240 * MPH,
                    utc=60 * MPH, r1=150 * FOOT, xtc0=-149.4 * FOOT, ytc0=0.0, formulation=args.formulation)
        hist = trajectory(case, n=601)
        path = plots.trajectory_figure(
            hist, Path(args.output) / f"fig_4-1_car_run2_{args.formulation}.png",
            title=f"Table 4-11 run 2 (Fig. 4-1): car, Region II tornado, {args.formulation}")
        print(path)
        return 0
    if args.what == "sweep":
        if not args.input or not args.x or not args.y:
            raise ValueError("plot sweep: needs RESULTS, --x and --y")
        path = plots.sweep_file_figure(args.input, args.x, args.y.split(","), args.output,
                                       reference=args.reference or args.report or "auto", series=args.by)
        print(path)
        return 0
    raise ValueError(f"plot: unknown figure {args.what!r}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tmjax", description="Tornado-missile trajectories (EPRI/JPL 1978 model) in JAX.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("sweep", help="run a sweep spec (TOML) to Parquet/CSV")
    p.add_argument("spec", help="sweep spec file (see tmjax/sweep.py)")
    p.add_argument("-o", "--output", help="output file (default out/<spec>.parquet)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: one per core, at most one per chunk; "
                        "measured 1.58x faster than one process on 2 cores, benchmarks/workers.py)")
    p.add_argument("--chunk-size", type=int, default=64, help="cases per committed chunk (default 64; the unit of --resume and progress: "
                   "results do not depend on it; a multiple of [solver] vector_width avoids padding)")
    p.add_argument("--resume", action="store_true", help="keep finished chunks of an interrupted run")
    p.add_argument("--scheduler", help="dask.distributed scheduler address (e.g. tcp://host:8786)")
    p.add_argument("--csv", action="store_true", help="write CSV (+ .meta.json) instead of Parquet")
    p.add_argument("--show", action="store_true", help="print the result table")
    p.add_argument("--histories", help="comma-separated case indices whose time histories to save "
                   "(long-form Parquet OUT.histories.parquet)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("sensitivity", help="derivatives of outputs wrt case parameters (autodiff)")
    p.add_argument("spec", help="sweep spec file")
    p.add_argument("-o", "--output", default="out/sensitivity.parquet", help="output .parquet or .csv")
    p.add_argument("--outputs", default="max_speed,range", help="comma-separated outputs")
    p.add_argument("--wrt", default="vmax,utc,r1", help="comma-separated parameters (case fields, azimuth)")
    p.set_defaults(func=_cmd_sensitivity)

    p = sub.add_parser("worst-case", help="maximise an output over bounded variables (multi-start BFGS)")
    p.add_argument("spec", help="worst-case spec file (TOML, see tmjax/worst_case.py)")
    p.add_argument("-o", "--output", help="output directory (default out/<spec>/)")
    p.add_argument("--grid", action="store_true",
                   help="also evaluate the spec's [grid] by brute force and compare (counts trajectories)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_worst_case)

    p = sub.add_parser("validate", help="reproduce the report's Tables 4-2..4-6, 4-11")
    p.add_argument("-o", "--output", default="validation", help="output directory (default validation/)")
    p.add_argument("--tables", help="comma-separated subset, e.g. 4-3,4-11")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("plot", help="figures: wind | car-sample | sweep")
    p.add_argument("what", choices=["wind", "car-sample", "sweep"])
    p.add_argument("input", nargs="?", help="results file (plot sweep)")
    p.add_argument("-o", "--output", default="figures", help="output directory (default figures/)")
    p.add_argument("--x", help="x column (plot sweep)")
    p.add_argument("--y", help="comma-separated y columns (plot sweep)")
    p.add_argument("--formulation", default="jpl1978", help="car-sample formulation (default jpl1978)")
    p.add_argument("--reference", help="plot sweep: overlay the report's stated values of this figure "
                   "(fig_4-2 .. fig_4-6, tmjax/data/report_figures.toml) or 'none'; default: the "
                   "figure whose spec produced RESULTS")
    p.add_argument("--report", help=argparse.SUPPRESS)  # old spelling of --reference
    p.add_argument("--by", help="plot sweep: column whose values are separate curves (default: the "
                   "figure's series, else missile when it varies)")
    p.set_defaults(func=_cmd_plot)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"tmjax {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
