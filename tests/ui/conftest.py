import shutil
import socket
import threading
import time

import pytest
import uvicorn

from hydromodal.config import RigConfig
from hydromodal.ui.panel import Panel
from hydromodal.ui.server import create_app, uvicorn_config

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--disable-dev-shm-usage"]


def chromium_path() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        raise RuntimeError("Debian's chromium is required for the browser tests: `make test` "
                           "installs it (apt-get install chromium)")
    return path


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Heartbeat:
    """Acknowledges stream frames for ``client`` as its page would (tests that drive the
    panel over HTTP alone and need control for longer than the grace)."""

    def __init__(self, panel, client):
        self.panel, self.client = panel, client
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(0.2):
            self.panel.heartbeat(self.client, time.monotonic())

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)


class Served:
    def __init__(self, tmp_path, token=None, ema=False):
        self.panel = Panel(RigConfig(), runs_dir=tmp_path / "runs")
        self.token = token
        self.port = _free_port()
        self.desk = None
        if ema:  # the EMA page's desk, as `hydromodal serve` builds it
            from hydromodal.ema.desk import EmaDesk

            self.desk = EmaDesk(self.panel.cfg, tmp_path / "runs")
        self.app = create_app(self.panel, token, port=self.port, ema=self.desk)
        self.server = uvicorn.Server(uvicorn_config(self.app, "127.0.0.1", self.port))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self):
        self.panel.start()
        self.thread.start()
        t0 = time.monotonic()
        while not (self.server.started and self.panel.ctl.time_s > 0.05):
            if time.monotonic() - t0 > 120:
                raise RuntimeError("server did not start")
            time.sleep(0.05)
        return self

    @property
    def url(self) -> str:
        q = f"?token={self.token}" if self.token else ""
        return f"http://127.0.0.1:{self.port}/{q}"

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(timeout=10)
        self.panel.close()


@pytest.fixture
def served(tmp_path):
    with Served(tmp_path) as s:
        yield s


@pytest.fixture
def served_ema(tmp_path):
    with Served(tmp_path, ema=True) as s:
        yield s


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium_path(), headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()
