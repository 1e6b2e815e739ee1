"""The built book, opened from a local folder (``file://``, no network) in headless Chromium.

Each page of the table of contents is loaded, in a window 1280 pixels wide, next to a copy of
itself that carries a small probe script; once MathJax has typeset the page and its fonts have
settled, the probe writes what it saw (math containers, TeX errors, untypeset math, display
equations wider than their column, images and whether they decoded, fonts) into the DOM,
which ``chromium --dump-dom`` returns. Every numbered chapter is also photographed into
``_build/screenshots/`` for a person to look at.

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
WINDOW = "--window-size=1280,4000"  # a common laptop width: displays must fit their column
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
  // The TeX of each display, read now, before MathJax replaces it, to name wide displays.
  const displays = [...document.querySelectorAll("article div.math")];
  const sources = displays.map((el) => el.textContent.replace(/\\s+/g, " ").trim().slice(0, 80));
  let typeset = !needsMathJax;
  let waiting = false;
  const started = Date.now();
  const report = (settled) => {
    const images = [...document.querySelectorAll("article img")];
    const ok = (img) => img.complete && img.naturalWidth > 0;
    const untypeset = [...document.querySelectorAll("article .math")].filter(
      (el) => !el.querySelector("mjx-container") && /^\\s*\\\\[\\(\\[]/.test(el.textContent));
    const fonts = [...document.fonts];
    // A typeset display wider than its column (less its equation number) runs off the page.
    const tooWide = [];
    displays.forEach((div, i) => {
      const math = div.querySelector("mjx-container mjx-math");
      if (!math) return;
      const number = div.querySelector(".eqno");
      const room = div.clientWidth - (number ? number.getBoundingClientRect().width : 0);
      const width = math.getBoundingClientRect().width;
      if (width > room + 0.5) {
        tooWide.push({tex: sources[i], width: Math.round(width), column: Math.round(room)});
      }
    });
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
      too_wide: tooWide,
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
        result = run_chromium(WINDOW, "--virtual-time-budget=30000", "--dump-dom", probed.as_uri())
        found = re.search(r'<pre id="browser-probe"[^>]*>(.*?)</pre>', result.stdout, re.S)
        if found:
            text = found.group(1).replace("&quot;", '"').replace("&lt;", "<").replace("&gt;", ">")
            return json.loads(text.replace("&amp;", "&"))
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
    built_book.skip_if_failed(name)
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
    wide = "\n".join(
        f"  {d['width']} px in a {d['column']} px column: {d['tex']}" for d in report["too_wide"]
    )
    assert not report["too_wide"], f"display equations wider than the page on {name}:\n{wide}"


def wide_display_page(page: Path) -> Path:
    """A copy of ``page`` with one display equation far wider than any column, at its end."""
    terms = " + ".join(f"a_{{{i}}} x^{{{i}}}" for i in range(60))
    display = f'<div class="math notranslate nohighlight">\\[ {terms} \\]</div>'
    html = page.read_text(encoding="utf-8")
    assert html.count("</article>") == 1, f"{page.name} has no single article element"
    copy = page.with_name(f"_wide_{page.name}")
    copy.write_text(html.replace("</article>", display + "</article>"), encoding="utf-8")
    return copy


@pytest.mark.book_build
def test_probe_reports_a_display_wider_than_its_column(built_book: BuiltBook) -> None:
    """The width check of ``test_page_renders_offline`` can fail: a long display trips it."""
    page = built_book.html / "book" / "notation.html"
    assert page.exists(), f"notation.html was not built:\n{built_book.log[-3000:]}"
    report = probe(wide_display_page(page))
    assert report["settled"] and report["containers"] > 0, report
    assert len(report["too_wide"]) == 1, report["too_wide"]
    wide = report["too_wide"][0]
    assert wide["width"] > 2 * wide["column"] and wide["tex"].startswith("\\[ a_{0} x^{0}")


@pytest.mark.book_build
@pytest.mark.parametrize("name", numbered_chapters())
def test_chapter_screenshot(built_book: BuiltBook, name: str) -> None:
    """A full-width photograph of each chapter's first screens, math and figures visible."""
    built_book.skip_if_failed(name)
    page = built_book.html / f"{name}.html"
    assert page.exists(), f"{name}.html was not built"
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    target = SCREENSHOTS / f"{Path(name).name}.png"
    target.unlink(missing_ok=True)
    result = run_chromium(
        WINDOW,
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
