"""One failing chapter costs one failure, not the build and every page check after it.

A small book is laid out in a temporary folder with this repository's ``conftest.py``, its
``_config.yml`` and MathJax, and its build and browser tests: an introduction, a chapter that
runs, and a chapter with one failing cell. ``pytest`` runs there as ``make test`` runs it
here, and the one failure it reports must be that cell: the build succeeds, renders the
failed chapter as it ran (without executing it again), and the page checks leave that
chapter out with a message instead of failing on it.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from conftest import ROOT

HEADER = """---
jupytext:
  text_representation:
    extension: .md
    format_name: myst
kernelspec:
  display_name: Python 3
  language: python
  name: python3
---
"""
GOOD = HEADER + """
(chap-good)=
# A chapter that runs

The kernel of a constant plant is $k(x) = -b e^{b x}$.

```{code-cell} ipython3
import math
print(f"k(1) = {-2 * math.exp(2):.4f}")
```
"""
BAD = HEADER + """
(chap-bad)=
# A chapter with one failing cell

A reference to {ref}`chap-good`, and math: $u_t = u_x$.

```{code-cell} ipython3
value = 1 + 1
```

```{code-cell} ipython3
assert value == 3, "this cell fails on purpose"
```

```{code-cell} ipython3
print("a later cell still runs")
```
"""
INTRO = """# A small book

Math, so that the browser test looks for it: $\\int_0^1 k(1-y) u(y)\\,dy$.
"""
TOC = {
    "format": "jb-book",
    "root": "book/intro",
    "parts": [
        {
            "caption": "Chapters",
            "numbered": True,
            "chapters": [{"file": "book/01_good"}, {"file": "book/02_bad"}],
        }
    ],
}
# The page checks that apply to any book (the others name pages of this one).
CHECKS = "not api_reference and not wider_than and not screenshot"


def lay_out_book(folder: Path) -> None:
    for name in ("conftest.py", "_config.yml"):
        shutil.copy(ROOT / name, folder / name)
    (folder / "_toc.yml").write_text(yaml.safe_dump(TOC, sort_keys=False))
    (folder / "pytest.ini").write_text(
        "[pytest]\ntestpaths = tests book\n"
        "addopts = --nbval-lax --nbval-current-env -p no:cacheprovider\n"
    )
    book = folder / "book"
    book.mkdir()
    shutil.copytree(ROOT / "book" / "_ext", book / "_ext")
    shutil.copytree(ROOT / "book" / "_static", book / "_static")
    shutil.copy(ROOT / "book" / "references.bib", book / "references.bib")
    for name, text in [("intro", INTRO), ("01_good", GOOD), ("02_bad", BAD)]:
        (book / f"{name}.md").write_text(text)
    (folder / "tests").mkdir()
    for name in ("test_book_build.py", "test_browser.py"):
        shutil.copy(ROOT / "tests" / name, folder / "tests" / name)


def outcomes(report: Path) -> dict[str, str]:
    """Test id -> "passed", "failed" or "skipped", from a JUnit XML report."""
    results = {}
    for case in ET.parse(report).getroot().iter("testcase"):
        name = f"{case.get('classname')}::{case.get('name')}"
        kinds = {child.tag for child in case}
        results[name] = (
            "failed" if kinds & {"failure", "error"} else
            "skipped" if "skipped" in kinds else "passed"
        )
    return results


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs chromium (make browser)")
def test_a_failing_cell_is_the_only_failure(tmp_path: Path) -> None:
    if not (ROOT / "book" / "_static" / "mathjax" / "tex-chtml.js").is_file():
        pytest.skip("needs MathJax in book/_static/mathjax (make mathjax)")
    lay_out_book(tmp_path)
    report = tmp_path / "report.xml"
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-k", CHECKS, f"--junitxml={report}",
         f"--basetemp={tmp_path / 'run'}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=900,
    )
    log = result.stdout[-6000:] + result.stderr[-2000:]
    results = outcomes(report)
    failed = sorted(name for name, kind in results.items() if kind == "failed")
    assert failed == ["book.02_bad.md::Cell 1"], log
    assert result.returncode == 1, log
    # The chapter's other cells ran, the build rendered it, and its page checks stepped aside.
    assert results["book.02_bad.md::Cell 2"] == "passed", log
    assert results["tests.test_book_build::test_book_builds_without_warnings"] == "passed", log
    skipped = sorted(name for name, kind in results.items() if kind == "skipped")
    assert skipped == [
        "tests.test_book_build::test_notebook_downloads[book/02_bad]",
        "tests.test_browser::test_page_renders_offline[book/02_bad]",
    ], log
    assert results["tests.test_browser::test_page_renders_offline[book/01_good]"] == "passed"
    # It was rendered from the run, with its error (a build that executed it again would have
    # failed on that error: the configuration raises on execution errors).
    page = next((tmp_path / "run").glob("**/_build/html/book/02_bad.html"))
    text = page.read_text(encoding="utf-8")
    assert "this cell fails on purpose" in text and "a later cell still runs" in text
