"""Offer every notebook page for download both as ``.ipynb`` and as MyST ``.md``.

sphinx-book-theme's download menu lists the page's source file, and adds the executed
``.ipynb`` only when a launch provider (Binder, JupyterHub, Colab) is configured, which needs
a public repository URL that this book does not have. This extension completes the menu for
every page with a kernel:

* a page built from ``.md`` gets the executed notebook that myst-nb wrote to
  ``jupyter_execute/`` (outputs included), copied to ``_sources/``;
* a page built from an executed ``.ipynb`` (as the test suite does) gets its MyST Markdown
  text, written with jupytext to ``_sources/``.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import jupytext
from sphinx.application import Sphinx
from sphinx.util import logging

LOGGER = logging.getLogger(__name__)
GROUP_LABEL = "download-buttons"


def _is_notebook(app: Sphinx, pagename: str) -> bool:
    return "kernelspec" in app.env.metadata.get(pagename, {})


def _link(url: str, text: str, tooltip: str, label: str) -> dict[str, str]:
    return {
        "type": "link",
        "url": url,
        "text": text,
        "tooltip": tooltip,
        "icon": "fas fa-code" if text == ".ipynb" else "fas fa-file",
        "label": label,
    }


def add_notebook_downloads(
    app: Sphinx, pagename: str, templatename: str, context: dict[str, Any], doctree: Any
) -> None:
    """``html-page-context`` handler, run after the theme has built its download menu."""
    if doctree is None or not _is_notebook(app, pagename):
        return
    group = next(
        (b for b in context.get("header_buttons", []) if b.get("label") == GROUP_LABEL), None
    )
    if group is None:
        return
    offered = {button.get("text") for button in group["buttons"]}
    sources = Path(app.outdir) / "_sources"
    url = f"{context['pathto']('_sources', 1)}/{pagename}"
    if ".ipynb" not in offered:
        executed = Path(app.outdir).parent / "jupyter_execute" / f"{pagename}.ipynb"
        if not executed.exists():
            LOGGER.warning("no executed notebook %s to offer for download", executed)
            return
        target = sources / f"{pagename}.ipynb"
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(executed, target)
        group["buttons"].insert(
            0, _link(f"{url}.ipynb", ".ipynb", "Download notebook file", "download-notebook")
        )
    if ".md" not in offered:
        notebook = jupytext.read(app.env.doc2path(pagename))
        target = sources / f"{pagename}.md"
        target.parent.mkdir(parents=True, exist_ok=True)
        jupytext.write(notebook, target, fmt="md:myst")
        group["buttons"].insert(
            1, _link(f"{url}.md", ".md", "Download as MyST Markdown", "download-markdown")
        )


def setup(app: Sphinx) -> dict[str, Any]:
    # sphinx-book-theme builds the header buttons at priority 501.
    app.connect("html-page-context", add_notebook_downloads, priority=600)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
