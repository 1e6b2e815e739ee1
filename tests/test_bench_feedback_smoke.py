"""Chapter 5's comparison script stays runnable (its timings are never asserted here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def test_feedback_benchmark_quick_run() -> None:
    result = subprocess.run(
        [
            sys.executable,
            "bench_feedback.py",
            "--quick",
            "--learner",
            "composition-k",
            "--data",
            "paper",
        ],
        cwd=BENCHMARKS,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert "composition-k" in result.stdout
    rows = json.loads((BENCHMARKS / "results" / "feedback.quick.json").read_text())["rows"]
    assert rows[0]["epochs"] == 1 and set(rows[0]["test"]) >= {"smooth", "trajectories"}
