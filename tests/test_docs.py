# The documentation site: built strict, served locally, every page opened in a real browser.
"""The site of ``mkdocs.yml`` (``docs/``, extra ``docs``) and the generated tables on it.

* ``mkdocs build --strict`` passes: every internal link, anchor, image and snippet resolves;
* served on 127.0.0.1, every page opens in a headless Chromium (Debian's ``/usr/bin/chromium``
  driven by playwright) with no page or console error, no same-origin request that fails or
  answers 4xx/5xx, every ``<img>`` decoded and every ``<video>`` showing a frame, and no request
  outside the site (no fonts or scripts from elsewhere);
* each generated table sits between its markers in the file its command writes.

The build skips without mkdocs and the browser test without playwright or Chromium.
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
MEDIA_TIMEOUT_S = 15.0


def _chromium() -> str | None:
    for candidate in ("/usr/bin/chromium", shutil.which("chromium")):
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return None


# ---------------------------------------------------------------- the generated tables


def _between(path: Path, label: str) -> str:
    text = path.read_text()
    start, end = f"<!-- {label}:start -->", f"<!-- {label}:end -->"
    assert text.count(start) == 1 and text.count(end) == 1, f"{path}: {label} markers"
    assert text.index(start) < text.index(end), f"{path}: {label} markers out of order"
    return text.split(start, 1)[1].split(end, 1)[0]


def test_each_generated_table_is_on_the_page_its_command_writes() -> None:
    """``benchmarks.paper`` writes the benchmark table into the README and the statistical
    rows into the Benchmark page, ``benchmarks.grid`` the leaderboard into the grid page,
    ``baselines.study`` the study table into ``baselines/README.md`` and the learned-policies
    page; the README keeps only the benchmark table."""
    from baselines import study
    from benchmarks import grid, paper

    targets = {
        "benchmark-table": [paper.README],
        "stats-table": [paper.STATS_PAGE],
        "grid-leaderboard": [grid.PAGE],
        "study-table": list(study.README_PAGES),
    }
    assert paper.README == REPO / "README.md"
    for label, pages in targets.items():
        for page in pages:
            assert page.is_file(), page
            assert page == REPO / "README.md" or page.parent in (REPO / "docs", REPO / "baselines")
            assert _between(page, label).strip(), f"{page}: {label} is empty"
    readme = (REPO / "README.md").read_text()
    for label in ("stats-table", "grid-leaderboard", "study-table"):
        assert f"<!-- {label}:start -->" not in readme, f"README.md still holds {label}"


def test_the_snippets_the_site_includes_exist() -> None:
    """Every ``--8<-- "file:section"`` of a page names a file with both section markers (the
    strict build fails otherwise too; this says which one, without mkdocs)."""
    import re

    found = 0
    for page in sorted((REPO / "docs").rglob("*.md")):
        for path, section in re.findall(r'^--8<-- "([^":]+)(?::([\w-]+))?"$', page.read_text(),
                                        re.M):  # fmt: skip
            found += 1
            source = REPO / path
            assert source.is_file(), f"{page.name} includes {path}, which does not exist"
            if section:
                text = source.read_text()
                for side in ("start", "end"):
                    marker = f"--8<-- [{side}:{section}]"
                    assert text.count(marker) == 1, f"{page.name}: {path} lacks {marker}"
    assert found >= 4


# ---------------------------------------------------------------- the site


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    pytest.importorskip("mkdocs", reason="mkdocs is not installed (extra `docs`)")
    pytest.importorskip("material", reason="mkdocs-material is not installed (extra `docs`)")
    pytest.importorskip("mkdocstrings", reason="mkdocstrings is not installed (extra `docs`)")
    out = tmp_path_factory.mktemp("site")
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout}\n{done.stderr}"
    print(f"mkdocs build --strict: {time.perf_counter() - start:.1f} s")
    return out


def _pages(site: Path) -> list[str]:
    return sorted(p.relative_to(site).as_posix() for p in site.rglob("*.html"))


def test_the_site_builds_strict_with_every_page(site: Path) -> None:
    pages = set(_pages(site))
    for page in ("index.html", "design.html", "benchmark.html", "grid.html", "learned.html",
                 "api/env.html", "benchmarks/results/claims.html"):  # fmt: skip
        assert page in pages, f"{page} not built"
    # the figures and clips of benchmarks/results/ are served beside the pages
    assert (site / "benchmarks/results/fig_grid.png").is_file()
    assert (site / "benchmarks/results/clips/case2.2.mp4").is_file()
    # the Sphinx roles of the docstrings are plain code in the API pages
    assert ":class:" not in (site / "api/config.html").read_text()


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args) -> None:
        pass


@pytest.fixture(scope="module")
def served(site: Path):
    handler = functools.partial(_Quiet, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()


_BROKEN_IMAGES = """() => Array.from(document.images)
    .filter(i => !i.complete || i.naturalWidth === 0)
    .map(i => i.currentSrc || i.src)"""
_MEDIA_SETTLED = """() => Array.from(document.querySelectorAll('video'))
    .every(v => v.error || (v.readyState >= 2 && v.videoWidth > 0))"""
_BROKEN_VIDEOS = """() => Array.from(document.querySelectorAll('video'))
    .filter(v => v.error || v.readyState < 2 || v.videoWidth === 0)
    .map(v => `${v.currentSrc || v.src} (readyState ${v.readyState}, error ${
        v.error ? v.error.code : null})`)"""


def test_every_page_opens_in_chromium(site: Path, served: str) -> None:
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright is not installed (extra `docs`)"
    )
    chromium = _chromium()
    if chromium is None:
        pytest.skip("no Chromium at /usr/bin/chromium or on PATH (apt-get install chromium)")
    problems: list[str] = []
    current = {"page": ""}

    def note(what: str) -> None:
        problems.append(f"{current['page']}: {what}")

    def route(route) -> None:  # the site's own requests only; anything else is refused
        if route.request.url.startswith(served):
            route.continue_()
        else:
            note(f"request outside the site: {route.request.url}")
            route.abort()

    def response(resp) -> None:
        if resp.url.startswith(served) and resp.status >= 400:
            note(f"HTTP {resp.status} for {resp.url}")

    def failed(request) -> None:
        # ERR_ABORTED: cancelled by the browser when the test moves to the next page (the
        # favicon, the search worker); a missing file answers 404, caught above
        if request.url.startswith(served) and "ERR_ABORTED" not in (request.failure or ""):
            note(f"request failed: {request.url} ({request.failure})")

    def console(message) -> None:
        if message.type == "error":
            note(f"console error: {message.text}")

    pages = _pages(site)
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        try:
            context = browser.new_context()
            context.route("**/*", route)
            tab = context.new_page()
            tab.on("pageerror", lambda error: note(f"page error: {error}"))
            tab.on("console", console)
            tab.on("response", response)
            tab.on("requestfailed", failed)
            for page in pages:
                current["page"] = page
                tab.goto(served + page, wait_until="load")
                for src in tab.evaluate(_BROKEN_IMAGES):
                    note(f"image does not load: {src}")
                if tab.evaluate("() => document.querySelectorAll('video').length"):
                    try:
                        tab.wait_for_function(
                            _MEDIA_SETTLED, timeout=MEDIA_TIMEOUT_S * 1000, polling=100
                        )
                    except sync_api.TimeoutError:
                        pass  # the videos still not ready are reported below
                for video in tab.evaluate(_BROKEN_VIDEOS):
                    note(f"video does not load: {video}")
        finally:
            browser.close()
    assert len(pages) > 20, pages
    assert not problems, "\n".join(problems)
