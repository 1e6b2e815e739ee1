"""The built book, opened from a local folder (``file://``, no network) in headless Chromium.

Each page of the table of contents is loaded next to a copy of itself that carries a small
probe script; once MathJax has typeset the page and its fonts have settled, the probe writes
what it saw (math containers, TeX errors, untypeset math, images and whether they decoded,
fonts) into the DOM, which ``chromium --dump-dom`` returns. Every numbered chapter is also
photographed into ``_build/screenshots/`` for a person to look at.

Chromium is Debian's ``chromium`` package; ``make test`` (``make browser``) installs it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
import yaml

from conftest import ROOT, BuiltBook, toc_pages

SCREENSHOTS = ROOT / "_build" / "screenshots"
ATTEMPTS = 2
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--hide-scrollbars",
)
PROBE = """
<script>
(() => {
  // Report once the page, MathJax (if the page has it) and the fonts have settled, or
  // after 20 s of (virtual) time with "settled": false, so that a report always appears.
  // MathJax's script is deferred: it replaces window.MathJax (the configuration) later.
  const needsMathJax = !!document.querySelector('script[src*="tex-chtml"]');
  let typeset = !needsMathJax;
  let waiting = false;
  const started = Date.now();
  const report = (settled) => {
    const images = [...document.querySelectorAll("article img")];
    const ok = (img) => img.complete && img.naturalWidth > 0;
    const untypeset = [...document.querySelectorAll("article .math")].filter(
      (el) => !el.querySelector("mjx-container") && /^\\s*\\\\[\\(\\[]/.test(el.textContent));
    const fonts = [...document.fonts];
    const probe = document.createElement("pre");
    probe.id = "browser-probe";
    probe.textContent = JSON.stringify({
      settled: settled,
      mathjax: !!(window.MathJax && window.MathJax.version),
      containers: document.querySelectorAll("mjx-container").length,
      errors: document.querySelectorAll("mjx-merror").length,
      untypeset: untypeset.length,
      images: images.length,
      broken: images.filter((img) => !ok(img)).map((img) => img.getAttribute("src")),
      fonts_loaded: fonts.filter((f) => f.status === "loaded").map((f) => f.family),
      fonts_failed: fonts.filter((f) => f.status === "error").map((f) => f.family),
    });
    document.body.appendChild(probe);
  };
  const poll = setInterval(() => {
    const startup = window.MathJax && window.MathJax.startup;
    if (!typeset && !waiting && startup && startup.promise) {
      waiting = true;
      startup.promise.then(() => { typeset = true; });
    }
    const settled = document.readyState === "complete" && typeset &&
      document.fonts.status === "loaded";
    if (settled || Date.now() - started > 20000) {
      clearInterval(poll);
      report(settled);
    }
  }, 100);
})();
</script>
"""


def chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("Chromium is not installed: run `make browser` (Debian package chromium)")


def run_chromium(*args: str) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
            capture_output=True,
            text=True,
            timeout=180,
            env={**os.environ, "HOME": profile},
        )


def probe(page: Path) -> dict:
    """Open ``page`` (via a probed copy in the same folder) and return the probe's report."""
    probed = page.with_name(f"_probe_{page.name}")
    probed.write_text(
        page.read_text(encoding="utf-8").replace("</body>", PROBE + "</body>"), encoding="utf-8"
    )
    for _ in range(ATTEMPTS):  # a busy machine can make one run of Chromium fail
        result = run_chromium("--virtual-time-budget=30000", "--dump-dom", probed.as_uri())
        found = re.search(r'<pre id="browser-probe"[^>]*>(.*?)</pre>', result.stdout, re.S)
        if found:
            return json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    raise AssertionError(
        f"the probe did not report for {page.name} in {ATTEMPTS} attempts "
        f"(exit {result.returncode}, {len(result.stdout)} characters of DOM): "
        f"{result.stderr[-2000:]}"
    )


def numbered_chapters() -> list[str]:
    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    return [c["file"] for p in toc["parts"] if p.get("numbered") for c in p["chapters"]]


def has_math(page: Path) -> bool:
    return 'class="math' in page.read_text(encoding="utf-8")


@pytest.mark.book_build
@pytest.mark.parametrize("name", toc_pages())
def test_page_renders_offline(built_book: BuiltBook, name: str) -> None:
    page = built_book.html / f"{name}.html"
    assert page.exists(), f"{name}.html was not built:\n{built_book.log[-3000:]}"
    report = probe(page)
    assert report["settled"], f"{name} did not finish loading: {report}"
    if has_math(page):
        assert report["mathjax"], f"MathJax did not load on {name}: {report}"
        assert report["containers"] > 0, f"no math was typeset on {name}: {report}"
        assert not any("MJX" in family for family in report["fonts_failed"]), report
    assert report["errors"] == 0, f"MathJax reported TeX errors on {name}: {report}"
    assert report["untypeset"] == 0, f"math left untypeset on {name}: {report}"
    assert not report["broken"], f"images that did not load on {name}: {report['broken']}"


@pytest.mark.book_build
@pytest.mark.parametrize("name", numbered_chapters())
def test_chapter_screenshot(built_book: BuiltBook, name: str) -> None:
    """A full-width photograph of each chapter's first screens, math and figures visible."""
    page = built_book.html / f"{name}.html"
    assert page.exists(), f"{name}.html was not built"
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    target = SCREENSHOTS / f"{Path(name).name}.png"
    target.unlink(missing_ok=True)
    result = run_chromium(
        "--window-size=1280,4000",
        "--virtual-time-budget=30000",
        f"--screenshot={target}",
        page.as_uri(),
    )
    assert target.exists(), result.stderr[-3000:]
    header = target.read_bytes()[:24]
    assert header[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(header[16:20], "big"), int.from_bytes(header[20:24], "big")
    assert (width, height) == (1280, 4000)
    report = probe(page)
    assert report["containers"] >= 20, f"too little math typeset on {name}: {report}"
    assert report["images"] >= 1 and not report["broken"], report
