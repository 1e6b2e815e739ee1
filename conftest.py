"""Collect the book's MyST Markdown chapters as nbval notebooks.

nbval only collects ``.ipynb`` files, and the repository keeps none. This collector reads a
chapter with jupytext and hands its code cells to nbval's own cell items, so that every cell
runs in one kernel and an assert that fails fails the test. When a chapter has run, its
notebook, outputs included, is written to ``_build/executed/``; the book-build test then
renders those notebooks instead of executing every chapter a second time.
"""

from __future__ import annotations

import shutil
from collections import defaultdict
from pathlib import Path

import jupytext
import nbformat
import pytest
from nbval.plugin import IPyNbCell, IPyNbFile, find_comment_markers, find_metadata_tags

ROOT = Path(__file__).parent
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
        if not items or any(item.test_outputs is None or item.failed for item in items):
            return  # not every cell ran cleanly: leave no partial notebook behind
        for count, item in enumerate(items, start=1):
            item.cell.outputs = [nbformat.from_dict(out) for out in item.test_outputs]
            item.cell.execution_count = count
            for out in item.cell.outputs:
                if out.output_type == "execute_result":
                    out.execution_count = count
        EXECUTED.mkdir(parents=True, exist_ok=True)
        nbformat.write(self.nb, str(EXECUTED / (Path(self.fspath).stem + ".ipynb")))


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
