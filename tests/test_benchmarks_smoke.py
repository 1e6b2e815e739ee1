"""The benchmark scripts stay runnable (their timings are never asserted here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def test_kernel_benchmark_quick_run() -> None:
    result = subprocess.run(
        [sys.executable, "bench_kernels.py", "--quick"],
        cwd=BENCHMARKS,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert "kernel, trapezoid" in result.stdout
    rows = json.loads((BENCHMARKS / "results" / "kernels.quick.json").read_text())["rows"]
    assert all(row["seconds"] > 0 for row in rows)


def test_chapter_times_quick_run() -> None:
    result = subprocess.run(
        [sys.executable, "chapter_times.py", "--quick", "book/01_kernel"],
        cwd=BENCHMARKS,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    record = json.loads((BENCHMARKS / "results" / "chapter_times.quick.json").read_text())
    entry = record["chapters"]["book/01_kernel"]
    assert entry["seconds"] > 0 and len(entry["load_before"]) == 3
    assert record["machine"]["cores"]


def test_chapter_times_refuses_unknown_pages() -> None:
    result = subprocess.run(
        [sys.executable, "chapter_times.py", "--quick", "book/nonexistent"],
        cwd=BENCHMARKS,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode != 0 and "book/nonexistent" in result.stderr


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
