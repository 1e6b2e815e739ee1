"""How long each chapter takes to execute: ``python benchmarks/chapter_times.py [PAGE ...]``.

Runs every chapter of ``_toc.yml``, the numbered ones and the appendix (or only the pages
named, e.g. ``book/01_kernel``), top to bottom in a fresh Jupyter kernel, as ``make book``
does, and records its wall-clock time with the load average of the machine before and after,
in ``benchmarks/results/chapter_times.json``. Entries of chapters not run this time are kept,
so a new chapter is added with ``python benchmarks/chapter_times.py book/0N_name``. The page
``book/running.md`` shows the table; a chapter missing from the file shows as not measured.

The load average matters: on a shared machine other work slows the chapters down, so a
time is an upper bound for an idle machine of the same kind. ``--quick`` runs a chapter but
writes ``chapter_times.quick.json`` (for the smoke test), never the recorded table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jupytext
import yaml
from nbclient import NotebookClient
from timing import RESULTS, machine

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 1800


def book_chapters() -> list[str]:
    """The chapters of ``_toc.yml`` in order (all parts but the reference pages).

    For example ``book/01_kernel``, ..., ``book/appendix_benchmarks``.
    """
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    return [
        chapter["file"]
        for part in toc["parts"]
        if part.get("caption") != "Reference"
        for chapter in part["chapters"]
    ]


def execute(page: str) -> float:
    """Execute the chapter ``page`` in a fresh kernel; return the wall-clock seconds."""
    source = ROOT / f"{page}.md"
    notebook = jupytext.read(source)
    client = NotebookClient(
        notebook,
        timeout=TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(source.parent)}},
    )
    start = time.perf_counter()
    client.execute()
    return time.perf_counter() - start


def measure(page: str) -> dict[str, object]:
    load_before = os.getloadavg()
    seconds = execute(page)
    load_after = os.getloadavg()
    return {
        "seconds": round(seconds, 2),
        "load_before": [round(v, 2) for v in load_before],
        "load_after": [round(v, 2) for v in load_after],
        "date": machine()["date"],
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pages", nargs="*", help="pages to run (default: every chapter)")
    parser.add_argument("--quick", action="store_true", help="write chapter_times.quick.json")
    args = parser.parse_args(argv)
    chapters = book_chapters()
    pages = args.pages or chapters
    unknown = [p for p in pages if p not in chapters]
    if unknown:
        sys.exit(f"not chapters of _toc.yml: {', '.join(unknown)}")
    path = RESULTS / ("chapter_times.quick.json" if args.quick else "chapter_times.json")
    record = json.loads(path.read_text()) if path.exists() else {"chapters": {}}
    for page in pages:
        print(f"executing {page} ...", flush=True)
        record["chapters"][page] = measure(page)
        print(f"  {record['chapters'][page]['seconds']:.1f} s", flush=True)
    record["machine"] = machine()
    record["chapters"] = {p: record["chapters"][p] for p in chapters if p in record["chapters"]}
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps(record, indent=2) + "\n")
    print("wrote", path)


if __name__ == "__main__":
    main()
