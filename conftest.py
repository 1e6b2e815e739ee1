"""Collect the book's MyST Markdown chapters as nbval notebooks.

nbval only collects ``.ipynb`` files, and the repository keeps none. This collector reads a
chapter with jupytext and hands its code cells to nbval's own cell items, so that every cell
runs in one kernel and an assert that fails fails the test. When a chapter has run, its
notebook, outputs included, is written to ``_build/executed/``; the session fixture
``built_book`` then renders those notebooks instead of executing every chapter a second time,
once for all the tests that look at the built book (the build itself, the browser checks).

One failure costs one failure: a chapter with a failing cell is written too, its error shown
in the failing cell's output, beside a marker ``NAME.failed`` that names the failed cells. The
build renders it as it ran, without executing it again, and the tests of the built pages
(``BuiltBook.failed``) leave out what that chapter's own failure already reports.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import jupytext
import nbformat
import pytest
import yaml
from hypothesis import settings as hypothesis_settings
from nbval.plugin import IPyNbCell, IPyNbFile, find_comment_markers, find_metadata_tags

ROOT = Path(__file__).parent

# Property-based tests draw the same examples on every run: CI results do not depend on luck.
hypothesis_settings.register_profile("deterministic", derandomize=True, print_blob=True)
hypothesis_settings.load_profile("deterministic")
EXECUTED = ROOT / "_build" / "executed"


def is_chapter_notebook(path: Path) -> bool:
    """A Markdown file under ``book/`` with jupytext front matter and a kernel."""
    if path.suffix != ".md" or path.parent.name != "book":
        return False
    head = path.read_text(encoding="utf-8")[:2000]
    return head.startswith("---") and "jupytext:" in head and "kernelspec:" in head


class MystNotebook(IPyNbFile):
    """An nbval notebook collector for a jupytext MyST Markdown chapter."""

    def collect(self):
        self.nb = jupytext.read(str(self.fspath))
        self.cell_items: list[IPyNbCell] = []
        for cell_num, cell in enumerate(c for c in self.nb.cells if c.cell_type == "code"):
            options = defaultdict(bool, find_metadata_tags(cell.metadata))
            options.update(dict(find_comment_markers(cell.source)))
            options.setdefault("check", self.compare_outputs)
            item = IPyNbCell.from_parent(
                self, name=f"Cell {cell_num}", cell_num=cell_num, cell=cell, options=options
            )
            item.failed = False
            self.cell_items.append(item)
            yield item

    def teardown(self):
        super().teardown()
        items = getattr(self, "cell_items", [])
        failed = [item.name for item in items if item.failed]
        if not items or (not failed and any(item.test_outputs is None for item in items)):
            return  # only some cells were selected: leave no partial notebook behind
        for count, item in enumerate(items, start=1):
            outputs = item.test_outputs or []
            item.cell.outputs = [nbformat.from_dict(out) for out in outputs]
            item.cell.execution_count = count
            for out in item.cell.outputs:
                if out.output_type == "execute_result":
                    out.execution_count = count
        write_executed(Path(self.fspath).stem, self.nb, failed)


def write_executed(stem: str, notebook, failed: list[str]) -> None:
    """Write an executed chapter, and a marker naming its failed cells if it has any."""
    EXECUTED.mkdir(parents=True, exist_ok=True)
    nbformat.write(notebook, str(EXECUTED / f"{stem}.ipynb"))
    marker = EXECUTED / f"{stem}.failed"
    if failed:
        marker.write_text("\n".join(failed) + "\n", encoding="utf-8")
    else:
        marker.unlink(missing_ok=True)


def failed_chapters() -> dict[str, list[str]]:
    """The chapters of this session that failed under nbval: page name -> failed cells."""
    return {
        f"book/{marker.stem}": marker.read_text(encoding="utf-8").splitlines()
        for marker in EXECUTED.glob("*.failed")
    }


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    if isinstance(item, IPyNbCell):
        item.failed = getattr(item, "failed", False) or outcome.get_result().failed


def pytest_sessionstart(session):
    shutil.rmtree(EXECUTED, ignore_errors=True)


def pytest_collect_file(file_path: Path, parent):
    opt = parent.config.option
    if (opt.nbval or opt.nbval_lax) and is_chapter_notebook(file_path):
        return MystNotebook.from_parent(parent, path=file_path)
    return None


def pytest_collection_modifyitems(session, config, items):
    """Run the book build last: it renders the notebooks the chapter tests executed."""
    last = [item for item in items if item.get_closest_marker("book_build")]
    items[:] = [item for item in items if item not in last] + last


def pytest_configure(config):
    config.addinivalue_line("markers", "book_build: renders the whole book; runs last")


@pytest.fixture(scope="session")
def executed_dir() -> Path:
    """Where executed chapter notebooks are written."""
    return EXECUTED


def stage_book(stage: Path) -> None:
    """Copy the book's sources to ``stage``, swapping in the executed notebooks.

    A chapter that ran in this session, cleanly or not, is rendered as it ran (a failed one
    shows its error) and never executed a second time; a chapter that did not run in this
    session stays Markdown and is executed by the build itself, so that a build test run on
    its own is meaningful too.
    """
    shutil.copytree(ROOT / "book", stage / "book", ignore=shutil.ignore_patterns("*.ipynb"))
    for name in ("pkg", "data", "benchmarks"):
        if (ROOT / name).exists():
            (stage / name).symlink_to(ROOT / name)
    shutil.copy(ROOT / "_toc.yml", stage / "_toc.yml")
    executed = []
    for notebook in EXECUTED.glob("*.ipynb"):
        chapter = stage / "book" / (notebook.stem + ".md")
        if chapter.exists():
            chapter.unlink()
            shutil.copy(notebook, stage / "book" / notebook.name)
            executed.append(f"book/{notebook.name}")
    # Execute only what did not run here: myst-nb's "auto" mode would re-run any notebook with
    # a cell that has no output, so the executed ones are excluded from execution instead.
    config = yaml.safe_load((ROOT / "_config.yml").read_text())
    config["execute"]["execute_notebooks"] = "force"
    config["execute"]["exclude_patterns"] = executed
    (stage / "_config.yml").write_text(yaml.safe_dump(config))


@dataclass(frozen=True)
class BuiltBook:
    """The result of one ``jupyter-book build -W -n`` of the staged book."""

    returncode: int
    log: str
    html: Path
    failed: dict[str, list[str]]
    """Chapters that failed under nbval in this session (page -> failed cells): their pages
    show the error, and their own failure reports it, so page checks leave them out."""

    def skip_if_failed(self, name: str) -> None:
        """Skip a check of page ``name`` whose chapter already failed in this session."""
        if name in self.failed:
            pytest.skip(
                f"{name} failed under nbval in this session ({', '.join(self.failed[name])}); "
                "its page shows the error and its own test reports it"
            )


def toc_pages() -> list[str]:
    """Every page of ``_toc.yml``, root first, as paths without suffix."""
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    return [toc["root"]] + [c["file"] for p in toc["parts"] for c in p["chapters"]]


@pytest.fixture(scope="session")
def built_book(tmp_path_factory) -> BuiltBook:
    """Build the whole book once per session, after the chapters ran (``book_build`` tests)."""
    base = tmp_path_factory.mktemp("book")
    stage = base / "src"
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
            str(base / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    return BuiltBook(
        result.returncode,
        result.stdout + result.stderr,
        base / "out/_build/html",
        failed_chapters(),
    )
