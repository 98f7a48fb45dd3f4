"""The documentation site in a real browser: headless Chromium opens the built pages.

Marked ``docs``: run with ``python -m pytest -m docs`` after building the site (the command of
docs/development.md, "Documentation site"; the test builds it when ``docs/_build/html`` does not
exist). The browser is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
JSON messages on file descriptors 3 and 4), which needs nothing beyond the standard library and
the Debian ``chromium`` package, and which — unlike ``--dump-dom`` — can wait for the search
page's JavaScript to finish and ask each image whether it decoded. The pages are served over
HTTP on localhost, as a reader's browser would load them.

Screenshots go to ``docs/_build/screenshots/``. Without Chromium the test skips, saying so;
``SERVOVALVE_REQUIRE_BROWSER=1`` (set by .ci/run, which installs Chromium) makes that a failure.
"""

from __future__ import annotations

import base64
import functools
import html
import http.server
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import unquote, urljoin, urlsplit

import pytest

pytestmark = pytest.mark.docs

ROOT = Path(__file__).resolve().parents[1]
HTML = ROOT / "docs" / "_build" / "html"
SHOTS = ROOT / "docs" / "_build" / "screenshots"
#: page -> what it stands for: the front page, an API page, a gallery page, the theory page
PAGES = {"index.html": "front page", "api/servovalve.bench.html": "API page",
         "gallery/plot_01_paper_comparison.html": "gallery page", "theory.html": "theory page"}
SEARCH = "C5q"


def _chromium() -> str | None:
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))
                 if p), None)


class Browser:
    """A headless Chromium driven over the DevTools protocol on a pipe."""

    def __init__(self, exe: str, profile: Path):
        to_chrome_r, self._w = os.pipe()
        self._r, from_chrome_w = os.pipe()

        def fds():  # Chromium reads commands on fd 3 and writes replies on fd 4
            a, b = os.dup(to_chrome_r), os.dup(from_chrome_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             "--hide-scrollbars", "--remote-debugging-pipe", f"--user-data-dir={profile}"],
            preexec_fn=fds, pass_fds=(3, 4), stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target,
                                 flatten=True)["sessionId"]
        self.call("Page.enable", session=self.session)
        self.call("Emulation.setDeviceMetricsOverride", session=self.session, width=1280,
                  height=900, deviceScaleFactor=1, mobile=False)

    def _read(self, timeout: float) -> dict:
        import select

        while b"\0" not in self._buf:
            ready, _, _ = select.select([self._r], [], [], timeout)
            if not ready:
                raise TimeoutError("no reply from Chromium")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the pipe")
            self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, session: str | None = None, timeout: float = 60.0, **params):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        while True:
            reply = self._read(max(0.1, end - time.monotonic()))
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_event(self, method: str, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while True:
            for i, ev in enumerate(self.events):
                if ev.get("method") == method:
                    del self.events[: i + 1]
                    return
            self.events.append(self._read(max(0.1, end - time.monotonic())))

    def open(self, url: str) -> None:
        self.events.clear()
        self.call("Page.navigate", session=self.session, url=url)
        self.wait_event("Page.loadEventFired")

    def js(self, expression: str):
        r = self.call("Runtime.evaluate", session=self.session, expression=expression,
                      returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def screenshot(self, path: Path, height: int = 2400) -> None:
        h = min(height, int(self.js("document.documentElement.scrollHeight")))
        self.call("Emulation.setDeviceMetricsOverride", session=self.session, width=1280,
                  height=h, deviceScaleFactor=1, mobile=False)
        data = self.call("Page.captureScreenshot", session=self.session, format="png")["data"]
        self.call("Emulation.setDeviceMetricsOverride", session=self.session, width=1280,
                  height=900, deviceScaleFactor=1, mobile=False)
        path.write_bytes(base64.b64decode(data))

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=10)
        except Exception:  # noqa: BLE001 - the browser may already be gone
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        os.close(self._w)
        os.close(self._r)


@pytest.fixture(scope="module")
def site():
    """The built site, served on localhost: its base URL."""
    if not (HTML / "index.html").is_file():
        pytest.importorskip("sphinx", reason="the site needs the docs extra: "
                            "pip install '.[docs]'")
        subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-b",
                        "html", "docs", str(HTML)], cwd=ROOT, check=True)
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # the test's output is its assertions
            pass

    handler = functools.partial(Quiet, directory=str(HTML))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    exe = _chromium()
    if exe is None:
        msg = ("no Chromium: the site was not checked in a browser "
               "(apt-get install chromium)")
        if os.environ.get("SERVOVALVE_REQUIRE_BROWSER"):
            pytest.fail(msg)
        pytest.skip(msg)
    b = Browser(exe, tmp_path_factory.mktemp("chromium-profile"))
    yield b
    b.close()


# what the page itself says about its images, headings, references and links
_PAGE_STATE = """(() => ({
  title: document.title,
  h1: [...document.querySelectorAll('article h1, main h1, h1')].map(e => e.textContent.trim())
       .filter(t => t.length > 0),
  images: document.images.length,
  broken: [...document.images].filter(i => !i.complete || i.naturalWidth === 0)
          .map(i => i.getAttribute('src')),
  xrefs: [...document.querySelectorAll('.xref')].filter(e => !e.closest('a'))
         .map(e => e.textContent.trim()),
  links: [...document.querySelectorAll('a[href]')].map(a => a.getAttribute('href')),
  math: document.querySelectorAll('.math, mjx-container').length,
}))()"""


def _wait_images(b: Browser, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not b.js(
            "[...document.images].every(i => i.complete)"):
        time.sleep(0.2)


def _local_link_problems(page: str, links: list[str]) -> list[str]:
    """Links from ``page`` into the site whose file, or #anchor in it, does not exist."""
    bad = []
    base = f"http://site/{page}"
    for href in links:
        url = urlsplit(urljoin(base, href))
        if url.netloc != "site":
            continue
        target = HTML / unquote(url.path.lstrip("/"))
        if target.is_dir():
            target = target / "index.html"
        if not target.is_file():
            bad.append(href)
        elif url.fragment and target.suffix == ".html" and (
                f'id="{unquote(url.fragment)}"' not in target.read_text(errors="replace")):
            bad.append(href)
    return bad


@pytest.mark.parametrize("page", list(PAGES))
def test_page_renders_in_chromium(site, browser, page):
    SHOTS.mkdir(parents=True, exist_ok=True)
    browser.open(site + page)
    _wait_images(browser)
    state = browser.js(_PAGE_STATE)
    browser.screenshot(SHOTS / (page.replace("/", "_").removesuffix(".html") + ".png"))
    what = PAGES[page]
    assert state["h1"], f"{what} {page} has no heading"
    assert not state["broken"], f"{what} {page}: broken images {state['broken']}"
    assert not state["xrefs"], f"{what} {page}: unresolved cross-references {state['xrefs']}"
    bad = _local_link_problems(page, state["links"])
    assert not bad, f"{what} {page}: links to missing pages or anchors {bad}"
    if page == "gallery/plot_01_paper_comparison.html":
        assert state["images"] >= 1, "the gallery page shows no figure"


def test_search_finds_c5q(site, browser):
    browser.open(f"{site}search.html?q={SEARCH}")
    end = time.monotonic() + 30
    summary = ""
    while time.monotonic() < end:
        # the summary line is filled in once every result is shown ("Search finished, ...")
        summary = browser.js("(document.querySelector('#search-results .search-summary')"
                             " || {innerText: ''}).innerText.trim()")
        if summary:
            break
        time.sleep(0.25)
    found = browser.js("document.querySelectorAll('#search-results li').length")
    SHOTS.mkdir(parents=True, exist_ok=True)
    browser.screenshot(SHOTS / "search.png", height=1200)
    assert summary, "the search did not finish within 30 s"
    assert found > 0, f"the site's search returns nothing for {SEARCH!r}: {summary}"


def test_every_public_name_has_a_reference_entry(site):
    """Every name in ``servovalve.__all__`` and in the ``__all__`` of every module with an API
    page is an object of the built site's inventory."""
    import importlib

    from sphinx.util.inventory import InventoryFile

    with open(HTML / "objects.inv", "rb") as f:
        inv = InventoryFile.load(f, "", lambda base, uri: uri)
    names = {name for kind, entries in inv.items() if kind.startswith("py:") for name in entries}
    pages = sorted(p.stem for p in (HTML.parent.parent / "api").glob("servovalve.*.rst"))
    assert len(pages) >= 20, pages
    public = {m: importlib.import_module(m).__all__ for m in ["servovalve", *pages]}

    def documented(module: str, name: str) -> bool:
        # on its own page, or on the page of a module that also exports it (its home)
        return any(f"{m}.{name}" in names for m in [module, *pages] if name in public[m])

    missing = [f"{m}.{n}" for m, ns in public.items() for n in ns if not documented(m, n)]
    assert sum(map(len, public.values())) > 200  # the check really saw the public names
    assert not missing, f"public names without a reference entry: {missing}"


def test_internal_links_of_every_page_resolve(site):
    """Every link between the built pages (and to their images and downloads) names a file of
    the site, and every #anchor an id in the page it points to."""
    import re

    pages = sorted(HTML.rglob("*.html"))
    assert len(pages) > 30, pages
    bad, n = {}, 0
    for page in pages:
        text = page.read_text(errors="replace")
        links = re.findall(r'<a [^>]*href="([^"]+)"', text) + re.findall(r'<img [^>]*src="([^"]+)"',
                                                                          text)
        rel = str(page.relative_to(HTML))
        n += len(links)
        if problems := _local_link_problems(rel, [html.unescape(h) for h in links]):
            bad[rel] = problems
    assert n > 1000
    assert not bad, f"links to missing pages, files or anchors: {bad}"
