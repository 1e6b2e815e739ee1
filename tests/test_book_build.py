"""The whole book builds with warnings as errors and nitpicky references.

The build renders the chapter notebooks that the nbval tests of this session executed
(``_build/executed``), so each chapter runs once per test session. A chapter that did not
run cleanly here is executed by the build itself (myst-nb's ``auto`` mode), so this test
is meaningful on its own too.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
EXECUTED = ROOT / "_build" / "executed"


def stage_book(stage: Path) -> None:
    """Copy the book's sources to ``stage``, swapping in executed notebooks."""
    shutil.copytree(ROOT / "book", stage / "book", ignore=shutil.ignore_patterns("*.ipynb"))
    for name in ("pkg", "data", "benchmarks"):
        if (ROOT / name).exists():
            (stage / name).symlink_to(ROOT / name)
    shutil.copy(ROOT / "_toc.yml", stage / "_toc.yml")
    config = yaml.safe_load((ROOT / "_config.yml").read_text())
    config["execute"]["execute_notebooks"] = "auto"
    (stage / "_config.yml").write_text(yaml.safe_dump(config))
    for notebook in EXECUTED.glob("*.ipynb"):
        chapter = stage / "book" / (notebook.stem + ".md")
        if chapter.exists():
            chapter.unlink()
            shutil.copy(notebook, stage / "book" / notebook.name)


@pytest.mark.book_build
def test_book_builds_without_warnings(tmp_path: Path) -> None:
    stage = tmp_path / "src"
    stage.mkdir()
    stage_book(stage)
    jupyter_book = Path(sys.executable).with_name("jupyter-book")
    result = subprocess.run(
        [
            str(jupyter_book),
            "build",
            str(stage),
            "--warningiserror",
            "--nitpick",
            "--keep-going",
            "--path-output",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert result.returncode == 0, result.stdout[-6000:] + result.stderr[-6000:]
    html = tmp_path / "out" / "_build" / "html"
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    pages = [toc["root"]] + [c["file"] for p in toc["parts"] for c in p["chapters"]]
    for page in pages:
        assert (html / f"{page}.html").exists(), f"{page}.html was not built"
    for page in pages:
        text = (html / f"{page}.html").read_text(encoding="utf-8")
        assert "Traceback (most recent call last)" not in text, f"{page} shows a traceback"
