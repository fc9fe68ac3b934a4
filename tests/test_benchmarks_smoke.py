"""Benchmark scripts run in smoke mode so they cannot rot (no timing is asserted)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_workers_benchmark_smoke():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "workers.py"), "--smoke"],
                         capture_output=True, text=True, check=True, timeout=900)
    assert "identical results: True" in out.stdout
