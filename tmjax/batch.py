"""Batch execution of a sweep: chunked, atomic, resumable, local processes or Dask.

A sweep of N cases is cut into chunks of ``chunk_size`` cases (in spec order). Each chunk
is simulated independently and written atomically to ``OUT.parts/part-NNNNNN.parquet``
(write to a temporary file, then ``os.replace``), so a crash or ``kill -9`` never leaves a
corrupt part. ``resume=True`` skips the parts already present (a part is either complete
or absent), so a resumed run neither loses nor duplicates rows; the final file ``OUT`` is
assembled from the parts in chunk order, with metadata (tmjax version, spec hash, solver
settings, units of every column).

Execution: in-process (``workers=1``), a pool of local worker processes (each keeps its own
JAX runtime and compilation cache), or a ``dask.distributed`` cluster (``scheduler``).
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import pandas as pd

__all__ = ["run_sweep"]


def _simulate_chunk(cases, settings_kwargs, chunk_size):
    from .api import simulate
    from .solve import SolverSettings

    return simulate(cases, settings=SolverSettings(**settings_kwargs), chunk_size=chunk_size)


def _exit_with_parent(parent_pid: int, interval: float = 1.0) -> None:
    """Worker-process initializer: exit as soon as the parent process is gone.

    A ``kill -9`` of ``tmjax sweep`` cannot run any clean-up, and the pool's workers
    would otherwise live on (each with its JAX runtime, ~0.7 GB), finishing the chunks
    already handed to them and then waiting forever. The parts they would write are not
    needed: ``--resume`` reruns every chunk whose part is absent.
    """
    import threading
    import time

    def watch():
        while True:
            time.sleep(interval)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="tmjax-parent-watch", daemon=True).start()


def _write_atomic(df: pd.DataFrame, path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    df.to_parquet(tmp, index=False)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_histories(cases: list[dict], indices, out: Path, *, settings_kwargs=None, n: int = 401) -> Path:
    """Time histories of the selected cases as one long-form Parquet file (``case_index``, t, ...)."""
    from .api import trajectory
    from .solve import SolverSettings

    settings = SolverSettings(**(settings_kwargs or {}))
    frames = []
    for i in indices:
        if not 0 <= i < len(cases):
            raise ValueError(f"--histories: case index {i} outside 0..{len(cases) - 1}")
        h = trajectory(cases[i], n=n, settings=settings)
        h.insert(0, "case_index", i)
        frames.append(h)
    path = out.with_name(out.stem + ".histories.parquet")
    _write_atomic(pd.concat(frames, ignore_index=True), path)
    return path


def _effective_settings(settings_kwargs: dict) -> dict:
    """Every SolverSettings field as used (the spec's [solver] values over the defaults),
    so a file says which controller and vector width produced it even if defaults change."""
    import dataclasses

    from .solve import SolverSettings

    settings = SolverSettings(**settings_kwargs)
    return {f.name: getattr(settings, f.name) for f in dataclasses.fields(SolverSettings)}


def run_sweep(cases: list[dict], out: Path, *, settings_kwargs=None, chunk_size=64, workers=None,
              resume=False, scheduler=None, metadata=None, progress=True, fmt="parquet") -> pd.DataFrame:
    """Run ``cases`` chunk by chunk into ``out`` (see the module docstring); return all rows."""
    from . import __version__
    from .api import OUTPUT_COLUMNS
    from .cases import FIELDS

    settings_kwargs = dict(settings_kwargs or {})
    out = Path(out)
    parts_dir = out.with_name(out.name + ".parts")
    parts_dir.mkdir(parents=True, exist_ok=True)
    chunks = [cases[i:i + chunk_size] for i in range(0, len(cases), chunk_size)]
    names = [parts_dir / f"part-{k:06d}.parquet" for k in range(len(chunks))]
    if not resume:
        for p in parts_dir.glob("part-*.parquet*"):
            p.unlink()
    todo = [k for k in range(len(chunks)) if not names[k].exists()]
    if workers is None:  # one worker per core, never more than there are chunks to run
        workers = max(1, min(os.cpu_count() or 1, len(todo)))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cases), initial=len(cases) - sum(len(chunks[k]) for k in todo),
                   unit="case", desc="tmjax sweep")

    def done(k, df):
        df.insert(0, "case_index", range(k * chunk_size, k * chunk_size + len(df)))
        _write_atomic(df, names[k])
        if bar is not None:
            bar.update(len(df))

    if scheduler:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed

        client = Client(scheduler) if isinstance(scheduler, str) else scheduler
        futures = {client.submit(_simulate_chunk, chunks[k], settings_kwargs, chunk_size, pure=False): k
                   for k in todo}
        for fut in dask_completed(futures):
            done(futures[fut], fut.result())
    elif workers > 1:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                 initializer=_exit_with_parent, initargs=(os.getpid(),)) as pool:
            futures = {pool.submit(_simulate_chunk, chunks[k], settings_kwargs, chunk_size): k for k in todo}
            for fut in as_completed(futures):
                done(futures[fut], fut.result())
    else:
        for k in todo:
            done(k, _simulate_chunk(chunks[k], settings_kwargs, chunk_size))
    if bar is not None:
        bar.close()
    result = pd.concat([pd.read_parquet(p) for p in names], ignore_index=True)
    units = {f.name: f.unit for f in FIELDS} | OUTPUT_COLUMNS
    meta = {"tmjax_version": __version__, "solver_settings": _effective_settings(settings_kwargs), "units": units,
            **(metadata or {})}
    if fmt == "csv":
        tmp = out.with_suffix(out.suffix + ".tmp")
        result.to_csv(tmp, index=False)
        out.with_name(out.name + ".meta.json").write_text(json.dumps(meta, indent=2))
        os.replace(tmp, out)
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(result, preserve_index=False)
        table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                               b"tmjax": json.dumps(meta).encode()})
        tmp = out.with_suffix(out.suffix + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, out)
    return result
