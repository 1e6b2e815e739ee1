"""The benchmark scripts stay runnable (their timings are never asserted here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def test_foundation_benchmark_quick_run() -> None:
    result = subprocess.run(
        [sys.executable, "bench_foundation.py", "--quick"],
        cwd=BENCHMARKS,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert "kernel (trapezoid)" in result.stdout
    rows = json.loads((BENCHMARKS / "results" / "foundation.quick.json").read_text())["rows"]
    assert all(row["seconds"] > 0 for row in rows)


def test_pide_benchmarks_quick_run() -> None:
    for script, name in (
        ("bench_pide.py", "pide"),
        ("compare_pide_operators.py", "pide_operators"),
    ):
        result = subprocess.run(
            [sys.executable, script, "--quick"],
            cwd=BENCHMARKS,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert result.returncode == 0, result.stderr
        rows = json.loads((BENCHMARKS / "results" / f"{name}.quick.json").read_text())["rows"]
        assert all(row["seconds"] > 0 for row in rows)
