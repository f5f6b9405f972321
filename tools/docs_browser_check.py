"""Open every page of the documentation site in headless Chromium and fail when a table or
a code block is cut off.

    python tools/docs_browser_check.py SHOTS_DIR              # builds the site first
    python tools/docs_browser_check.py SHOTS_DIR --site site  # a site already built

Why a real browser: whether a wide table is clipped depends on the theme's CSS as a browser
lays it out (the readthedocs theme's ``white-space: nowrap`` once cut every wide table at
its column's edge), which no check of the Markdown or the HTML text can see.

For every page (``**/*.html`` of the site but ``404.html``) a copy with a small script
added is opened with ``chromium --headless --dump-dom``.  Once the page and the theme's own
scripts have run, the script measures every ``table`` and every code block (``pre``, or its
``code`` when that is what scrolls) at the window's width: an element whose content is
wider than the region it shows is *clipped* unless it, or an ancestor between it and the
clipping box, scrolls sideways (``overflow-x: auto`` or ``scroll``); content wider than the
window itself with nothing to scroll it counts too.  So does a table wider than its box
whose cells are kept on one line (``white-space: nowrap``) although their text could wrap:
its first columns fill the page and the rest hides behind a scroll bar at the table's end
(the readthedocs theme's way).  The report comes back in the dumped
DOM.  Then ``chromium --headless --screenshot`` writes ``SHOTS_DIR/<page>.png`` of the whole
page height (at most ``--max-height`` pixels) for a person to look at.

Prints one line per page with a clipped element (and what it is), then a count; exits 0
when nothing is clipped, 1 when something is, 2 on bad input: Chromium missing (one line
saying how to install it), a site folder without pages, a page Chromium cannot report on.
Chromium runs with a new empty profile, no network services and no sandbox (as root in a
container the sandbox cannot start); scroll bars are drawn, so a screenshot shows which
boxes scroll.
"""

from __future__ import annotations

import argparse
import html
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
REPORT_ID = "docs-browser-check"
SETTLE_MS = 1500
"""How long the page's own scripts get (virtual time) before the measurement: the theme
wraps tables in its scrolling boxes from JavaScript."""
TIMEOUT_S = 120

# Runs in the page: measures every table and code block, writes a JSON report into the DOM.
CHECK_SCRIPT = """
<script>
(function () {
  function scrolls(el) {
    var o = getComputedStyle(el).overflowX;
    return o === "auto" || o === "scroll";
  }
  function clips(el) {
    var o = getComputedStyle(el).overflowX;
    return o === "hidden" || o === "clip";
  }
  // Is the content of el (need px wide, from its left edge) all reachable?
  function problem(el, need) {
    var left = el.getBoundingClientRect().left;
    if (need > el.clientWidth + 1 && scrolls(el)) { return problem(el.parentElement, 0); }
    for (var node = el.parentElement; node && node !== document.documentElement;
         node = node.parentElement) {
      var r = node.getBoundingClientRect();
      if (scrolls(node)) {
        if (node.scrollWidth + 1 >= need) { return problem(node, r.width); }
      } else if (clips(node) && left + need > r.right + 1) {
        return "shows " + Math.round(r.right - left) + " px of " + Math.round(need);
      }
    }
    if (need && left + need > window.innerWidth + 1) {
      return "shows " + Math.round(window.innerWidth - left) + " px of " + Math.round(need)
        + " (wider than the window, nothing scrolls it)";
    }
    return null;
  }
  // A table wider than the box it shows, whose cells are kept on one line although their
  // text could wrap: the readthedocs theme's "white-space: nowrap" made every wide table
  // show its first column and hide the rest behind a scroll bar at the table's very end.
  function unwrapped(table, shown) {
    if (table.scrollWidth <= shown + 1) { return null; }
    var cells = table.querySelectorAll("td, th");
    for (var i = 0; i < cells.length; i++) {
      var ws = getComputedStyle(cells[i]).whiteSpace;
      if ((ws === "nowrap" || ws === "pre") && /\\S\\s+\\S/.test(cells[i].innerText || "")) {
        return "cells kept on one line (white-space: " + ws + "): needs "
          + Math.round(table.scrollWidth) + " px, shows " + Math.round(shown);
      }
    }
    return null;
  }
  function shownWidth(el) {
    for (var node = el.parentElement; node && node !== document.documentElement;
         node = node.parentElement) {
      if (getComputedStyle(node).overflowX !== "visible") { return node.clientWidth; }
    }
    return window.innerWidth - el.getBoundingClientRect().left;
  }
  function run() {
    var found = [];
    var items = Array.prototype.slice.call(document.querySelectorAll("article table, "
      + ".md-content table, .rst-content table, main table, article pre, main pre, "
      + ".rst-content pre"));
    var seen = new Set();
    items.forEach(function (el) {
      if (seen.has(el)) { return; }
      seen.add(el);
      var target = el;
      if (el.tagName === "PRE") {
        var code = el.querySelector("code");
        if (code && scrolls(code)) { target = code; }
      }
      var why = problem(target, target.scrollWidth);
      if (!why && el.tagName === "TABLE") { why = unwrapped(el, shownWidth(el)); }
      if (why) {
        var text = (el.innerText || "").replace(/\\s+/g, " ").trim().slice(0, 60);
        found.push({kind: el.tagName.toLowerCase(), why: why, text: text});
      }
    });
    var out = document.createElement("script");
    out.type = "application/json";
    out.id = "%s";
    out.textContent = JSON.stringify({
      clipped: found, checked: seen.size,
      height: Math.max(document.documentElement.scrollHeight, document.body.scrollHeight)
    });
    document.body.appendChild(out);
  }
  window.addEventListener("load", function () { setTimeout(run, 300); });
})();
</script>
""".replace("%s", REPORT_ID)


class CheckError(Exception):
    """Bad input or a page Chromium could not report on: one line, exit 2."""


@dataclass(frozen=True)
class PageReport:
    page: str
    checked: int
    clipped: list[dict[str, str]]
    height: int


def find_chromium(given: str | None) -> str:
    """The Chromium to run: ``given``, else the first of :data:`CHROMIUM_NAMES` on PATH."""
    if given is not None:
        path = shutil.which(given)
        if path is None:
            raise CheckError(f"--chromium {given}: no such program")
        return path
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path is not None:
            return path
    raise CheckError(
        "chromium not found (on Debian: apt-get install -y chromium; or give --chromium PATH)"
    )


def build_site(into: Path) -> Path:
    """``mkdocs build`` of this checkout into ``into`` (the strict build is ``make docs``'s
    job; this one only has to give pages to look at)."""
    mkdocs = Path(sys.executable).with_name("mkdocs")
    command = [str(mkdocs) if mkdocs.exists() else "mkdocs", "build", "--site-dir", str(into)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise CheckError(f"mkdocs build failed: {last}")
    return into


def site_pages(site: Path) -> list[Path]:
    """Every page of a built site, ``404.html`` left out (it has no content to check)."""
    if not site.is_dir():
        raise CheckError(f"{site}: no such folder")
    pages = sorted(p for p in site.rglob("*.html") if p.name != "404.html")
    if not pages:
        raise CheckError(f"{site}: no .html pages (is it a built site?)")
    return pages


def _chromium(chromium: str, profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    command = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args]
    try:
        return subprocess.run(
            command, capture_output=True, text=True, timeout=TIMEOUT_S, check=False
        )
    except subprocess.TimeoutExpired:
        raise CheckError(f"chromium did not finish within {TIMEOUT_S} s: {args[-1]}") from None


def check_page(chromium: str, page: Path, site: Path, work: Path, width: int) -> PageReport:
    """The page's report: a copy of it with :data:`CHECK_SCRIPT`, dumped after it ran."""
    text = page.read_text(errors="replace")
    probe = page.with_name(f".check-{page.name}")  # beside it: its relative links still work
    marked = text.replace("</body>", CHECK_SCRIPT + "</body>", 1)
    probe.write_text(marked if marked != text else text + CHECK_SCRIPT)
    try:
        done = _chromium(
            chromium,
            work / "profile",
            f"--window-size={width},1000",
            f"--virtual-time-budget={SETTLE_MS}",
            "--dump-dom",
            probe.as_uri(),
        )
    finally:
        probe.unlink(missing_ok=True)
    pattern = rf'<script type="application/json" id="{REPORT_ID}">(.*?)</script>'
    found = re.search(pattern, done.stdout, re.S)
    name = page.relative_to(site).as_posix()
    if found is None:
        last = (done.stderr.strip().splitlines() or ["no report in the dumped page"])[-1]
        raise CheckError(f"{name}: chromium gave no report ({last[:200]})")
    data = json.loads(html.unescape(found.group(1)))
    return PageReport(name, int(data["checked"]), list(data["clipped"]), int(data["height"]))


def screenshot(chromium: str, page: Path, shot: Path, work: Path, width: int, height: int) -> None:
    """A PNG of the whole page (its height as measured), for a person to look at."""
    shot.parent.mkdir(parents=True, exist_ok=True)
    done = _chromium(
        chromium,
        work / "profile",
        f"--window-size={width},{height}",
        f"--virtual-time-budget={SETTLE_MS}",
        f"--screenshot={shot}",
        page.as_uri(),
    )
    if not shot.is_file():
        last = (done.stderr.strip().splitlines() or ["no screenshot written"])[-1]
        raise CheckError(f"{shot}: chromium wrote no screenshot ({last[:200]})")


def shot_name(page: str) -> str:
    """``reference/cli/index.html`` -> ``reference-cli.png`` (``index.html`` -> ``index.png``)."""
    stem = page.removesuffix("index.html").removesuffix(".html").strip("/")
    return (stem.replace("/", "-") or "index") + ".png"


def run(args: argparse.Namespace) -> int:
    chromium = find_chromium(args.chromium)
    shots = Path(args.shots)
    if shots.exists() and not shots.is_dir():
        raise CheckError(f"{shots}: not a folder")
    shots.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="docs-browser-check-") as tmp:
        work = Path(tmp)
        if args.site:  # a copy: the probe pages are written beside the pages
            if not Path(args.site).is_dir():
                raise CheckError(f"--site {args.site}: no such folder")
            site = Path(shutil.copytree(args.site, work / "site"))
        else:
            site = build_site(work / "site")
        clipped = 0
        for page in site_pages(site):
            report = check_page(chromium, page, site, work, args.width)
            height = max(600, min(report.height, args.max_height))
            screenshot(chromium, page, shots / shot_name(report.page), work, args.width, height)
            if report.clipped:
                clipped += 1
                what = "; ".join(
                    f"{c['kind']} '{c['text']}': {c['why']}" for c in report.clipped[:3]
                )
                more = len(report.clipped) - 3
                print(
                    f"{report.page}: {len(report.clipped)} clipped: {what}"
                    + (f" (and {more} more)" if more > 0 else "")
                )
            elif args.verbose:
                print(f"{report.page}: ok ({report.checked} tables and code blocks)")
        pages = len(site_pages(site))
    print(f"{pages} pages, {clipped} with clipped tables or code blocks; screenshots in {shots}/")
    return 1 if clipped else 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python tools/docs_browser_check.py",
        description="Open every page of the docs site in headless Chromium, save a screenshot "
        "of each and fail when a table or code block is clipped.",
    )
    p.add_argument("shots", metavar="SHOTS_DIR", help="folder for one PNG per page")
    p.add_argument("--site", help="a built site folder (default: build this checkout's)")
    p.add_argument("--chromium", help="the browser to run (default: chromium on PATH)")
    p.add_argument("--width", type=int, default=1280, help="window width in px (default: 1280)")
    p.add_argument(
        "--max-height", type=int, default=12000, help="screenshot height cap in px (default: 12000)"
    )
    p.add_argument("-v", "--verbose", action="store_true", help="a line for every page")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not 200 <= args.width <= 10000 or not 200 <= args.max_height <= 50000:
        print(
            "docs_browser_check: --width and --max-height must be 200..10000 / 50000 px",
            file=sys.stderr,
        )
        return 2
    try:
        return run(args)
    except CheckError as exc:
        print(f"docs_browser_check: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"docs_browser_check: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    os.environ.setdefault("NO_MKDOCS_2_WARNING", "1")
    sys.exit(main())
