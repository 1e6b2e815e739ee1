"""The house rules of the chapters, checked on their sources.

Every figure is a captioned, named code cell that the text references with ``{numref}``; a
reproduced paper figure says so ("the paper's Figure N"); statements are sphinx-proof
directives with labels; every numbered chapter starts with its ``(chap-...)=`` label and
uses the book's one figure style. The paper's stability theorems keep the paper's numbers,
no assert compares constants only, and no chapter reads a path of the repository.
"""

from __future__ import annotations

import ast
import itertools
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


# The paper's Theorem 1 is the DeepONet approximation theorem; its stability results are
# Theorems 2 (approximate kernel), 3 (learned feedback law) and 4 (the PIDE).
PAPER_THEOREMS = {"thm-stability": 2, "thm-semiglobal-practical": 3, "thm-pide-stability": 4}
THEOREM_REFERENCE = re.compile(r"\{prf:ref\}`Theorem (\d+) <(thm-[\w-]+)>`")
REPOSITORY_PATH = re.compile(r"""["']\.\./(benchmarks|data|pkg|_toc\.yml)""")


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


@pytest.mark.parametrize("stem", [*notebooks(), "intro", "notation"])
def test_the_papers_theorems_keep_their_numbers(stem: str) -> None:
    path = ROOT / "book" / f"{stem}.md"
    text = path.read_text(encoding="utf-8")
    for number, label in THEOREM_REFERENCE.findall(text):
        if label in PAPER_THEOREMS:
            assert int(number) == PAPER_THEOREMS[label], (
                f"{stem}: {label} is the paper's Theorem {PAPER_THEOREMS[label]}, not {number}"
            )
    for match in re.finditer(r"(?:Theorem (\d) of the paper|paper's Theorem (\d))", text):
        number = int(match.group(1) or match.group(2))
        context = text[max(0, match.start() - 300) : match.end() + 300]
        if number == 1:
            assert "approximation" in context, f"{stem}: the paper's Theorem 1 is the DeepONet one"


def constant_only(node: ast.AST) -> bool:
    """An expression made of literals and ``np`` functions only: nothing measured."""
    for child in ast.walk(node):
        if isinstance(child, ast.Name) and child.id != "np":
            return False
        if isinstance(child, ast.Subscript):
            return False
    return True


@pytest.mark.parametrize("stem", notebooks())
def test_no_assert_compares_constants_only(stem: str) -> None:
    notebook, _ = read(stem)
    for cell in notebook.cells:
        if cell.cell_type != "code":
            continue
        for node in ast.walk(ast.parse(cell.source)):
            if not isinstance(node, ast.Assert):
                continue
            for comparison in (n for n in ast.walk(node.test) if isinstance(n, ast.Compare)):
                operands = [comparison.left, *comparison.comparators]
                for left, right in itertools.pairwise(operands):
                    assert not (constant_only(left) and constant_only(right)), (
                        f"{stem}: an assert compares two constants: {ast.unparse(comparison)}"
                    )


@pytest.mark.parametrize("stem", notebooks())
def test_chapters_read_no_repository_paths(stem: str) -> None:
    notebook, _ = read(stem)
    code = "\n".join(c.source for c in notebook.cells if c.cell_type == "code")
    found = REPOSITORY_PATH.search(code)
    assert found is None, (
        f"{stem} reads {found.group()!r}: use nobackstep_tutorial.resources.benchmark_results "
        "or load_pretrained, which work wherever the package is installed"
    )


EXERCISE = re.compile(r"^:{3,}\{exercise\}.*\n((?::[\w-]+:.*\n)*)", re.M)
SOLUTION = re.compile(r"^:{3,}\{solution(?:-start)?\} *([\w-]+)", re.M)
SOLUTION_END = re.compile(r"^:{3,}\{solution-end\}", re.M)


@pytest.mark.parametrize("stem", numbered_chapters())
def test_every_chapter_ends_with_four_solved_exercises(stem: str) -> None:
    notebook, text = read(stem)
    start = re.search(r"^## Exercises\s*$", text, re.M)
    assert start, f"{stem} has no '## Exercises' section"
    assert not re.search(r"^## ", text[start.end() :], re.M), (
        f"{stem}: the exercises must be the chapter's last section"
    )
    labels = []
    for match in EXERCISE.finditer(text):
        label = re.search(r":label: *([\w-]+)", match.group(1))
        assert label, f"{stem}: an exercise without :label:"
        labels.append(label.group(1))
    assert len(labels) >= 4, f"{stem} has {len(labels)} exercises, at least four are needed"
    assert len(set(labels)) == len(labels), f"{stem}: two exercises share a label"
    solved = SOLUTION.findall(text)
    for label in labels:
        assert solved.count(label) == 1, f"{stem}: exercise {label} needs exactly one solution"
    gated = len(re.findall(r"^:{3,}\{solution-start\}", text, re.M))
    assert gated == len(SOLUTION_END.findall(text)), f"{stem}: a solution-start without end"
    # every gated solution runs code and ends with a hidden check that can fail
    current, checked = None, {}
    for cell in notebook.cells:
        if cell.cell_type == "markdown":
            for match in re.finditer(
                r"^:{3,}\{solution-start\} *([\w-]+)|^:{3,}\{solution-end\}", cell.source, re.M
            ):
                current = match.group(1)
                if current:
                    checked[current] = False
        elif current and "remove-cell" in cell.metadata.get("tags", []):
            checked[current] = checked[current] or "assert" in cell.source
    unchecked = [label for label, ok in checked.items() if not ok]
    assert not unchecked, f"{stem}: solutions without a hidden assert cell: {unchecked}"
