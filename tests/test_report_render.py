"""Rendered check: the report in headless Chromium is not blank, makes no network request,
and its interactive plots respond (a mouse-wheel zoom narrows the shared time range).

Network: Chromium is pointed at a local proxy (a TCP listener in this test), so every
http(s)/ws request it makes, for any host, shows up as a connection to it; nothing leaves
the machine. Chromium itself calls home even with background networking disabled (network
time, component update, accounts): those requests are recognised by their host and method
(:data:`BROWSER_SERVICES`) and also appear for an empty page; every other request counts as
the page's. Web fonts are never excused. A control page with one external image proves the
detector works. The zoom test drives Chromium over the DevTools protocol (a websocket to
its --remote-debugging-port): it records every request the page makes (Network domain),
scrolls to the tracking plot, sends a real wheel event and reads the Bokeh x range before
and after. Skipped if chromium is absent (.ci/install-chromium.sh installs it); in CI
(CI=true) that is a failure.
"""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import needs

from auvlog.report import build_report, write_report
from auvlog.sim import simulate
from auvlog.sim.scenario import scenario_from_dict

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists()
                                        else None)
pytestmark = needs(CHROMIUM is not None, "chromium (.ci/install-chromium.sh)")


BROWSER_SERVICES = re.compile(
    rb"^(?:GET|POST|CONNECT) (?:https?://)?(?:clients\d*\.google\.com|update\.googleapis\.com|"
    rb"accounts\.google\.com|redirector\.gvt1\.com|[a-z0-9-]+\.gvt1\.com|"
    rb"optimizationguide-pa\.googleapis\.com|safebrowsing\.googleapis\.com)[:/ ]")
"""Chromium's own service requests (never a page's): network time, updates, accounts."""
FONTS = re.compile(rb"fonts\.(?:googleapis|gstatic)\.com")


def page_requests(requests: list[bytes]) -> list[bytes]:
    """The requests that are not Chromium's own calls home."""
    return [r for r in requests if FONTS.search(r) or not BROWSER_SERVICES.match(r)]


class _Proxy:
    """Counts TCP connections (and the first bytes of each) on a loopback port."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.requests: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            with conn:
                conn.settimeout(1.0)
                try:
                    self.requests.append(conn.recv(200))
                except OSError:
                    self.requests.append(b"")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


def _flags(port: int, profile: str) -> list[str]:
    return ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-default-apps", "--disable-extensions", "--no-default-browser-check",
            "--metrics-recording-only", f"--proxy-server=http://127.0.0.1:{port}",
            "--proxy-bypass-list=<-loopback>", f"--user-data-dir={profile}"]


def _screenshot(page: Path, out: Path, port: int) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [CHROMIUM, *_flags(port, profile), f"--screenshot={out}", "--window-size=1280,3000",
             "--virtual-time-budget=3000", page.resolve().as_uri()],
            capture_output=True, timeout=90, check=False)


@pytest.fixture(scope="module")
def report_html(tmp_path_factory: pytest.TempPathFactory) -> Path:
    sc = scenario_from_dict({
        "name": "render", "duration_s": 60.0,
        "setpoints": {"u_d": {"value": 0.8}, "psi_d": {"steps": [[0.0, 0.0], [30.0, 0.5]]},
                      "z_d": {"value": 1.5}, "theta_d": {"value": 0.0}},
    })
    frame = simulate(sc, "smc-dob", noise=True, seed=1).frame.iloc[::10].reset_index(drop=True)
    rep = build_report(frame, REPO / "vehicles" / "auv-r.toml", smoother=False)
    return write_report(rep, tmp_path_factory.mktemp("render") / "report.html")


def test_rendered_report_not_blank_and_offline(report_html: Path, tmp_path: Path) -> None:
    from PIL import Image

    proxy = _Proxy()
    try:
        shot = tmp_path / "shot.png"
        res = _screenshot(report_html, shot, proxy.port)
        assert shot.exists(), res.stderr.decode(errors="replace")[-2000:]
    finally:
        proxy.close()
    img = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert img.shape[0] >= 1000
    assert img.std() > 10.0, "screenshot is blank"
    # Figures, not only text: many distinct grey levels across the page.
    assert len(np.unique(img.astype(int))) > 100
    assert page_requests(proxy.requests) == [], page_requests(proxy.requests)


def test_detector_sees_an_external_request(tmp_path: Path) -> None:
    page = tmp_path / "control.html"
    page.write_text('<!DOCTYPE html><html><body><p>control</p>'
                    '<img src="http://example.invalid/pixel.png"></body></html>', encoding="utf-8")
    proxy = _Proxy()
    try:
        _screenshot(page, tmp_path / "control.png", proxy.port)
    finally:
        proxy.close()
    seen = page_requests(proxy.requests)
    assert seen, "the proxy detector saw nothing: the offline check would be vacuous"
    assert any(b"example.invalid" in r for r in seen)
    assert page_requests([b"GET http://fonts.googleapis.com/css HTTP/1.1"])



class _DevTools:
    """A headless Chromium and one tab, driven over the DevTools protocol (flat sessions)."""

    def __init__(self, proxy_port: int, profile: str) -> None:
        import websocket

        self.proc = subprocess.Popen(
            [CHROMIUM, *_flags(proxy_port, profile), "--remote-debugging-port=0",
             "--window-size=1280,1000", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        active = Path(profile) / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (active.exists() and len(active.read_text().split()) == 2):
            assert self.proc.poll() is None and time.monotonic() < deadline, "chromium did not start"
            time.sleep(0.1)
        port, browser = active.read_text().split()
        self.ws = websocket.create_connection(f"ws://127.0.0.1:{port}{browser}", timeout=60,
                                              suppress_origin=True)
        self.next_id = 0
        self.events: list[dict[str, Any]] = []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target,
                                 flatten=True)["sessionId"]
        for domain in ("Page", "Network", "Runtime"):
            self.call(f"{domain}.enable", session=True)

    def call(self, method: str, session: bool = False, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        self.ws.send(json.dumps(msg))
        while True:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == self.next_id:
                assert "error" not in reply, (method, reply["error"])
                return reply.get("result", {})
            self.events.append(reply)

    def js(self, expression: str) -> Any:
        res = self.call("Runtime.evaluate", session=True, expression=expression,
                        returnByValue=True, awaitPromise=True)
        assert "exceptionDetails" not in res, res["exceptionDetails"]
        return res["result"].get("value")

    def load(self, url: str, ready: str = "true", timeout_s: float = 60.0) -> None:
        """Navigate and wait until the page is loaded and ``ready`` (JS) is true."""
        self.call("Page.navigate", session=True, url=url)
        deadline = time.monotonic() + timeout_s
        while not self.js(f"document.readyState === 'complete' && ({ready})"):
            assert time.monotonic() < deadline, f"page not ready: {ready}"
            time.sleep(0.2)

    def requests(self) -> list[str]:
        return [e["params"]["request"]["url"] for e in self.events
                if e.get("method") == "Network.requestWillBeSent"]

    def close(self) -> None:
        self.ws.close()
        self.proc.terminate()
        self.proc.wait(20)


X_RANGE = "Bokeh.documents[0].get_model_by_name('{name}-x')"
PLOTS_READY = ("typeof Bokeh !== 'undefined' && Bokeh.documents.length > 0 && "
               "Bokeh.index !== undefined && Object.keys(Bokeh.index).length > 0")


def test_interactive_plot_zooms_offline(report_html: Path, tmp_path: Path) -> None:
    html = report_html.read_text(encoding="utf-8")
    assert "tracking-x" in html and "<script src" not in html
    proxy = _Proxy()
    dev = _DevTools(proxy.port, str(tmp_path / "profile"))
    try:
        dev.load(report_html.resolve().as_uri(), PLOTS_READY)
        before = dev.js(f"[{X_RANGE.format(name='tracking')}.start, "
                        f"{X_RANGE.format(name='tracking')}.end]")
        box = dev.js("(() => { const e = document.querySelector('#tracking figure.plot');"
                     " e.scrollIntoView(); const r = e.getBoundingClientRect();"
                     " return [r.left, r.top, r.width, r.height]; })()")
        x, y = box[0] + 0.5 * box[2], box[1] + 90  # inside the first (speed) panel
        for _ in range(3):
            dev.call("Input.dispatchMouseEvent", session=True, type="mouseWheel", x=x, y=y,
                     deltaX=0, deltaY=-300)
        time.sleep(0.5)
        after = dev.js(f"[{X_RANGE.format(name='tracking')}.start, "
                       f"{X_RANGE.format(name='tracking')}.end]")
        # the other panels share the range: the depth panel shows the same window
        linked = dev.js("[Bokeh.documents[0].get_model_by_name('tracking-2').x_range.start, "
                        "Bokeh.documents[0].get_model_by_name('tracking-2').x_range.end]")
        resources = dev.js("performance.getEntriesByType('resource').map(e => e.name)")
        page = dev.requests()
        proxied = page_requests(proxy.requests)
        # the detector sees a page's external request (same browser, same tab)
        control = tmp_path / "control.html"
        control.write_text('<!DOCTYPE html><img src="http://example.invalid/pixel.png">',
                           encoding="utf-8")
        dev.load(control.resolve().as_uri())
        time.sleep(0.5)
        seen = dev.requests()[len(page):]
    finally:
        dev.close()
        proxy.close()
    width0, width1 = before[1] - before[0], after[1] - after[0]
    assert width0 > 50.0  # the whole 60 s mission
    assert 0.0 < width1 < 0.8 * width0, (before, after)
    assert after[0] >= before[0] - 1e-9 and after[1] <= before[1] + 1e-9
    assert linked == after
    assert [u for u in page if not u.startswith(("file:", "data:"))] == [], page
    assert [u for u in resources if not u.startswith(("file:", "data:"))] == [], resources
    assert proxied == [], proxied
    assert any("example.invalid" in u for u in seen), seen
    assert any(b"example.invalid" in r for r in page_requests(proxy.requests))
