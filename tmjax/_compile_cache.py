"""JAX persistent compilation cache for repeated runs.

Compiling a 6-DOF trajectory program takes seconds to tens of seconds; JAX can keep the
compiled executables on disk. tmjax enables this on import, in
``$TMJAX_CACHE_DIR`` (default ``~/.cache/tmjax/jax``). Set ``TMJAX_CACHE_DIR=off`` to
disable it. Dask/process workers each read the same directory.
"""

import os
from pathlib import Path

import jax


def configure_compilation_cache() -> str | None:
    """Point JAX's persistent cache at the tmjax cache directory; return it (None if off)."""
    setting = os.environ.get("TMJAX_CACHE_DIR", str(Path.home() / ".cache" / "tmjax" / "jax"))
    if setting.strip().lower() in ("", "0", "off", "none", "false"):
        return None
    try:
        Path(setting).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", setting)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return setting
