"""Test configuration: x64 and strict dtype/rank promotion for every test (as diffrax does).

Test tiers, by where an expected value comes from (named in each test's docstring):
* analytic   — closed-form physics or mathematics;
* report     — a number printed in the 1978 report (line numbers in the OCR text);
* self       — self-generated regression values (tmjax's own earlier output).
"""

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture(autouse=True)
def _strict_promotion():
    with jax.numpy_dtype_promotion("strict"), jax.numpy_rank_promotion("raise"):
        yield
