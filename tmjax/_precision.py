"""Floating-point precision of tmjax.

tmjax runs in float64 by default: trajectories are integrated to tight tolerances
(rtol 1e-8) and sensitivities are checked against finite differences, both of which
need double precision. The switch is made once, when :mod:`tmjax` is imported, by
``jax.config.update("jax_enable_x64", True)``.

To opt into float32 (faster on some accelerators, *not* recommended for validation
work), set the environment variable ``TMJAX_FLOAT32=1`` before importing tmjax, or
call ``jax.config.update("jax_enable_x64", False)`` yourself after importing it.
"""

import os

import jax


def configure_precision() -> bool:
    """Enable float64 unless ``TMJAX_FLOAT32`` is set; return whether x64 is on."""
    use_float32 = os.environ.get("TMJAX_FLOAT32", "0").strip().lower() in ("1", "true", "yes")
    jax.config.update("jax_enable_x64", not use_float32)
    return not use_float32
