"""The house rules of the chapters, checked on their sources.

Every figure is a captioned, named code cell that the text references with ``{numref}``; a
reproduced paper figure says so ("the paper's Figure N"); statements are sphinx-proof
directives with labels; every numbered chapter starts with its ``(chap-...)=`` label and
uses the book's one figure style.
"""

from __future__ import annotations

import re

import jupytext
import pytest
import yaml

from conftest import ROOT, is_chapter_notebook

DRAWS = re.compile(r"plt\.show\(\)|kernel_explorer\(")
STATEMENT = re.compile(
    r"^(`{3,}|:{3,})\{prf:(lemma|theorem|definition|remark|proposition|corollary|example|"
    r"conjecture|axiom|criterion|assumption)\}.*\n((?::[\w-]+:.*\n)*)",
    re.M,
)


def notebooks() -> list[str]:
    return [p.stem for p in sorted((ROOT / "book").glob("*.md")) if is_chapter_notebook(p)]


def numbered_chapters() -> list[str]:
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    files = [c["file"] for p in toc["parts"] if p.get("numbered") for c in p["chapters"]]
    return [f.split("/")[-1] for f in files]


def read(stem: str):
    notebook = jupytext.read(ROOT / "book" / f"{stem}.md")
    text = "\n".join(c.source for c in notebook.cells if c.cell_type == "markdown")
    return notebook, text


def figures(notebook) -> list[dict]:
    found = []
    for cell in notebook.cells:
        if cell.cell_type != "code":
            continue
        figure = cell.metadata.get("mystnb", {}).get("figure")
        if figure is not None or DRAWS.search(cell.source):
            found.append({"source": cell.source, "figure": figure or {}})
    return found


@pytest.mark.parametrize("stem", notebooks())
def test_every_figure_is_captioned_named_and_referenced(stem: str) -> None:
    notebook, text = read(stem)
    for figure in figures(notebook):
        meta, first_line = figure["figure"], figure["source"].splitlines()[0]
        assert meta.get("caption"), f"{stem}: a figure without caption ({first_line!r})"
        name = meta.get("name", "")
        assert name.startswith("fig-"), f"{stem}: figure name {name!r} must start with fig-"
        assert f"{{numref}}`{name}`" in text, f"{stem}: {name} is never referenced"
        for match in re.finditer(r"Figure \d+", meta["caption"]):
            before = meta["caption"][: match.start()]
            assert before.endswith(("paper's ", "paper\u2019s ")), (
                f"{stem}: {name} cites {match.group()} without saying it is the paper's"
            )


@pytest.mark.parametrize("stem", notebooks())
def test_statements_are_labelled(stem: str) -> None:
    _, text = read(stem)
    for match in STATEMENT.finditer(text):
        assert ":label:" in match.group(3), f"{stem}: a {match.group(2)} without :label:"


@pytest.mark.parametrize("stem", numbered_chapters())
def test_chapter_opens_with_its_label_and_uses_the_book_style(stem: str) -> None:
    notebook, text = read(stem)
    assert re.match(r"\s*\(chap-[\w-]+\)=\n#", text), f"{stem} must start with (chap-...)="
    code = "\n".join(c.source for c in notebook.cells if c.cell_type == "code")
    if figures(notebook):
        assert "use_book_style()" in code, f"{stem} draws figures without use_book_style()"
