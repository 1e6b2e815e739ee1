"""ruff over the package, the tests and the chapters (converted to Python by jupytext)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import jupytext

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from conftest import is_chapter_notebook  # noqa: E402

RUFF = Path(sys.executable).with_name("ruff")


def run_ruff(*paths: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(RUFF), "check", "--no-cache", *map(str, paths)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )


def test_ruff_on_package_tests_and_benchmarks() -> None:
    targets = [
        p
        for p in (
            ROOT / "pkg",
            ROOT / "tests",
            ROOT / "benchmarks",
            ROOT / "book" / "_ext",
            ROOT / "conftest.py",
        )
        if p.exists()
    ]
    result = run_ruff(*targets)
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_on_chapters() -> None:
    out = ROOT / "_build" / "chapters"
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.py"):
        old.unlink()
    chapters = [p for p in sorted((ROOT / "book").glob("*.md")) if is_chapter_notebook(p)]
    assert chapters, "no chapter notebooks found"
    for chapter in chapters:
        notebook = jupytext.read(chapter)
        notebook.metadata["jupytext"] = {
            "cell_metadata_filter": "-all",
            "notebook_metadata_filter": "-all",
        }
        jupytext.write(notebook, out / f"{chapter.stem}.py", fmt="py:percent")
    result = run_ruff(out)
    assert result.returncode == 0, result.stdout + result.stderr
