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


def test_deeponet_benchmark_quick_run() -> None:
    result = subprocess.run(
        [sys.executable, "bench_deeponet.py", "--quick"],
        cwd=BENCHMARKS,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    ablation = json.loads((BENCHMARKS / "results" / "deeponet_ablation.quick.json").read_text())
    labels = [row["change"] for row in ablation["rows"]]
    assert labels[0].startswith("paper network") and "full budget: the shipped recipe" in labels
    assert all(row["test_rel_l2"] > 0 for row in ablation["rows"])
    speed = json.loads((BENCHMARKS / "results" / "deeponet_speed.quick.json").read_text())
    assert all(row["seconds"] > 0 for row in speed["rows"])
