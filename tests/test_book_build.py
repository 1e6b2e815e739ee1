"""The whole book builds with warnings as errors and nitpicky references, and works offline.

The build (the session fixture ``built_book`` in ``conftest.py``) renders the chapter
notebooks that the nbval tests of this session executed (``_build/executed``), so each
chapter runs once per test session; a chapter that failed there is rendered as it ran (its
error shown) and left out of the page checks, and a chapter that did not run in this session
is executed by the build itself. The browser tests (``tests/test_browser.py``) look at the
same build.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import nobackstep_tutorial
from conftest import ROOT, BuiltBook, is_chapter_notebook, toc_pages

REMOTE_ASSET = re.compile(r"""<(?:script|link|img)\b[^>]*\b(?:src|href)=["'](?:https?:)?//""", re.I)
MATHJAX_SCRIPT = re.compile(r"""<script[^>]*src=["']([^"']*tex-chtml\.js)[^"']*["']""")


def pages(built: BuiltBook) -> dict[str, str]:
    return {name: (built.html / f"{name}.html").read_text(encoding="utf-8") for name in toc_pages()}


def notebook_pages() -> list[str]:
    return [name for name in toc_pages() if is_chapter_notebook(ROOT / f"{name}.md")]


@pytest.mark.book_build
def test_book_builds_without_warnings(built_book: BuiltBook) -> None:
    assert built_book.returncode == 0, built_book.log[-12000:]
    for name in toc_pages():
        page = built_book.html / f"{name}.html"
        assert page.exists(), f"{name}.html was not built"
        text = page.read_text(encoding="utf-8")
        if name not in built_book.failed:  # a failed chapter shows its error, reported already
            assert "Traceback (most recent call last)" not in text, f"{name} shows a traceback"


@pytest.mark.book_build
def test_mathjax_is_served_by_the_book(built_book: BuiltBook) -> None:
    """Math loads the bundled MathJax; no page loads anything from another host."""
    assert (built_book.html / "_static/mathjax/tex-chtml.js").is_file(), (
        "MathJax is missing from the build: run `make mathjax`"
    )
    fonts = built_book.html / "_static/mathjax/output/chtml/fonts/woff-v2"
    assert len(list(fonts.glob("*.woff"))) > 10
    for name, text in pages(built_book).items():
        assert not REMOTE_ASSET.search(text), f"{name} loads a remote asset"
        assert not re.search(r"https?://[^\"' ]*mathjax", text, re.I), f"{name}: MathJax CDN"
        if 'class="math' in text:
            scripts = MATHJAX_SCRIPT.findall(text)
            assert scripts, f"{name} has math but no MathJax script"
            assert all(s.split("/")[0] in ("_static", "..") for s in scripts), scripts


@pytest.mark.book_build
def test_widgets_degrade_to_static_figures(built_book: BuiltBook) -> None:
    for name, text in pages(built_book).items():
        assert "application/vnd.jupyter.widget-view+json" not in text, name
        assert "require.js" not in text and "embed-amd" not in text, name


@pytest.mark.book_build
@pytest.mark.parametrize("name", notebook_pages())
def test_notebook_downloads(built_book: BuiltBook, name: str) -> None:
    """Each chapter offers its .ipynb (with outputs) and its MyST .md, and both exist."""
    built_book.skip_if_failed(name)
    text = (built_book.html / f"{name}.html").read_text(encoding="utf-8")
    for suffix in (".ipynb", ".md"):
        href = f"_sources/{name}{suffix}"
        assert href in text, f"{name} has no {suffix} download"
        assert (built_book.html / href).is_file(), href
    notebook = (built_book.html / f"_sources/{name}.ipynb").read_text(encoding="utf-8")
    assert '"outputs": [\n' in notebook and '"output_type"' in notebook, "no outputs"


@pytest.mark.book_build
def test_api_reference_documents_every_public_module(built_book: BuiltBook) -> None:
    text = (built_book.html / "book/api.html").read_text(encoding="utf-8")
    package = Path(nobackstep_tutorial.__file__).parent
    modules = [  # every module and subpackage, e.g. nobackstep_tutorial.learning.fit
        ".".join(["nobackstep_tutorial", *p.relative_to(package).with_suffix("").parts])
        for p in sorted(package.rglob("*.py"))
        if p.stem[0] != "_" or p.stem == "__init__"
    ]
    modules = [m.removesuffix(".__init__") for m in modules]
    missing = [m for m in modules if f'id="module-{m}"' not in text]
    assert not missing, f"add these modules to book/api.md: {missing}"
    for name in nobackstep_tutorial.__all__:
        module = getattr(nobackstep_tutorial, name).__module__
        assert f'id="{module}.{name}"' in text, f"{name} is not documented in book/api.md"
