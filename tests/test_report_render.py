"""Rendered check: the report in headless Chromium is not blank and makes no network request.

Network: Chromium is pointed at a local proxy (a TCP listener in this test), so every
http(s)/ws request it makes, for any host, shows up as a connection to it; nothing leaves
the machine. Chromium itself calls home even with background networking disabled (network
time, component update, accounts): those requests are recognised by their host and method
(:data:`BROWSER_SERVICES`) and also appear for an empty page; every other request counts as
the page's. Web fonts are never excused. A control page with one external image proves the
detector works. Skipped if chromium is absent (.ci/install-chromium.sh installs it); in CI
(CI=true) that is a failure.
"""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import needs

from auvlog.report import build_report, write_report
from auvlog.scenario import scenario_from_dict
from auvlog.sim import simulate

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


def _screenshot(page: Path, out: Path, port: int) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--disable-default-apps", "--disable-extensions",
             "--no-default-browser-check", "--metrics-recording-only",
             f"--proxy-server=http://127.0.0.1:{port}", "--proxy-bypass-list=<-loopback>",
             f"--user-data-dir={profile}", f"--screenshot={out}", "--window-size=1280,3000",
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

