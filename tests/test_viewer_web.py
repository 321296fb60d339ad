"""`pherocom swarm --viewer web`: the web viewer is served on localhost, its gRPC stream carries
the swarm's entities, and headless Chromium (Debian's chromium) renders it.

Chromium has no GPU here: with --disable-gpu it falls back to SwiftShader (software WebGL
through ANGLE/Vulkan), which the rerun web viewer accepts ("Software rasterizer" badge).
"""

import base64
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import numpy as np
import pytest

pytest.importorskip("rerun")
pytest.importorskip("zenoh")
pytest.importorskip("pymunk")

from pherocom.tools import rerun_log as rl  # noqa: E402

ADDRESS = re.compile(r"rerun web viewer: (http://\S+)")
SHOT_DIR = Path(os.environ.get("PHEROCOM_SCREENSHOT_DIR", tempfile.gettempdir()))


@pytest.fixture(scope="module")
def web_swarm(tmp_path_factory):
    """A swarm that runs until stopped, with --viewer web; yields the printed address."""
    out = tmp_path_factory.mktemp("web") / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "pherocom", "swarm", "--env", "E1", "--robots", "3", "--duration", "0",
                          "--speedup", "10", "--out", str(out), "--viewer", "web", "--quiet"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    lines, found = [], threading.Event()
    state = {}

    def read():
        for line in p.stderr:
            lines.append(line)
            m = ADDRESS.search(line)
            if m:
                state["address"] = m.group(1)
            if "address" in state and "ready:" in "".join(lines):
                found.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        if not found.wait(90) or "address" not in state:
            pytest.fail("no web viewer address and ready line within 90 s:\n" + "".join(lines)[-2000:])
        yield {"address": state["address"], "out": out, "lines": lines}
    finally:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(60)
        except subprocess.TimeoutExpired:
            p.kill()


def grpc_url(address: str) -> str:
    return parse_qs(urlparse(address).query)["url"][0]


def test_web_page_and_data_stream_are_served(web_swarm, tmp_path):
    addr = web_swarm["address"]
    assert addr.startswith("http://127.0.0.1:")
    html = urllib.request.urlopen(addr, timeout=10).read().decode()
    assert "re_viewer" in html  # the viewer's loader script
    base = addr.split("?")[0].rstrip("/")
    wasm = urllib.request.urlopen(base + "/re_viewer_bg.wasm", timeout=30).read()
    assert wasm[:4] == b"\0asm" and len(wasm) > 1_000_000
    # the stream the page connects to: download it like a viewer would, for a few seconds
    url = grpc_url(addr)
    # rerun names the endpoint /proxy up to 0.46 and /relay from 0.47 (same gRPC service)
    assert url.startswith("rerun+http://127.0.0.1:") and url.rsplit("/", 1)[1] in ("proxy", "relay")
    rerun_exe = Path(sys.executable).parent / "rerun"
    import warnings

    from rerun.chunk import RrdReader

    want = {"world/map", "world/robots", "stats/task_points", "pheromone/r00", "pheromone/r01", "pheromone/r02"}
    ents: set[str] = set()
    deadline = time.monotonic() + 90
    attempt = 0
    while not want <= ents and time.monotonic() < deadline:  # until the maps have arrived (1 Hz per robot)
        attempt += 1
        d = tmp_path / f"dl{attempt}"
        dl = subprocess.Popen([str(rerun_exe) if rerun_exe.exists() else "rerun", "download", url, "-o", str(d)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(3.0)
        dl.send_signal(signal.SIGINT)
        dl.wait(20)
        for f in d.glob("*.rrd"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a streamed file has no footer
                ents |= {c.entity_path.lstrip("/") for c in RrdReader(str(f)).stream()}
    assert want <= ents, sorted(ents)


# -- headless Chromium over the DevTools protocol (pipe transport: stdlib only) ------------

class Chromium:
    def __init__(self, exe: str, size=(1600, 1000)):
        self.udd = tempfile.mkdtemp(prefix="pherocom-chromium-")
        r_in, w_in = os.pipe()
        r_out, w_out = os.pipe()

        def fds():  # chromium reads commands on fd 3 and writes replies on fd 4
            a, b = os.dup(r_in), os.dup(w_out)
            os.dup2(a, 3)
            os.dup2(b, 4)
            os.set_inheritable(3, True)
            os.set_inheritable(4, True)

        self.proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--enable-unsafe-swiftshader", f"--user-data-dir={self.udd}", f"--window-size={size[0]},{size[1]}",
             "--remote-debugging-pipe", "about:blank"],
            preexec_fn=fds, close_fds=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(r_in)
        os.close(w_out)
        self.w, self.r, self.buf, self.id, self.events = w_in, r_out, b"", 0, []

    def _read(self, timeout):
        end = time.time() + timeout
        while b"\0" not in self.buf:
            left = end - time.time()
            if left <= 0:
                raise TimeoutError("chromium did not answer")
            if select.select([self.r], [], [], left)[0]:
                chunk = os.read(self.r, 1 << 20)
                if not chunk:
                    raise EOFError("chromium closed the pipe")
                self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method, params=None, session=None, timeout=60):
        self.id += 1
        msg = {"id": self.id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        while True:
            m = self._read(timeout)
            if m.get("id") == self.id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def close(self):
        try:
            self.call("Browser.close", timeout=5)
        except Exception:  # noqa: BLE001
            pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        shutil.rmtree(self.udd, ignore_errors=True)


def _png_rgb(data: bytes) -> np.ndarray:
    import io

    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB")).astype(int)


def _has_colour(img: np.ndarray, rgb, tol: int = 24, min_pixels: int = 30) -> bool:
    return int((np.abs(img - np.asarray(rgb)).sum(axis=2) <= tol).sum()) >= min_pixels


@pytest.mark.slow
@pytest.mark.skipif(not shutil.which("chromium"), reason="Debian's chromium is not installed (apt-get install chromium)")
def test_web_viewer_renders_in_headless_chromium(web_swarm):
    """Screenshot the live page: not one colour; the world view shows the map's rooms and the robots,
    and robot 0's pheromone view its deposits."""
    c = Chromium(shutil.which("chromium"))
    try:
        target = c.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        s = c.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        c.call("Page.enable", session=s)
        c.call("Page.navigate", {"url": web_swarm["address"]}, session=s)
        renderer = c.call("Runtime.evaluate", {"returnByValue": True, "expression": (
            "(() => { const g = document.createElement('canvas').getContext('webgl2');"
            " if (!g) return 'no webgl2'; const d = g.getExtension('WEBGL_debug_renderer_info');"
            " return d ? g.getParameter(d.UNMASKED_RENDERER_WEBGL) : g.getParameter(g.RENDERER); })()")},
            session=s)["result"].get("value")
        rooms = rl._room_colors(7)
        robots = rl.colors_of([0, 1, 2])
        from matplotlib import colormaps

        bright = [tuple(int(255 * v) for v in colormaps["viridis"](x)[:3]) for x in np.linspace(0.45, 1.0, 12)]
        deadline = time.time() + 120
        while True:
            time.sleep(4.0)
            png = base64.b64decode(c.call("Page.captureScreenshot", {"format": "png"}, session=s)["data"])
            img = _png_rgb(png)
            h, w, _ = img.shape
            seen_rooms = sum(_has_colour(img, r, min_pixels=400) for r in rooms)
            seen_robots = sum(_has_colour(img, r) for r in robots)
            # robot 0's pheromone view (top of the right-hand grid): deposits show as bright viridis
            view0 = img[int(0.05 * h):int(0.40 * h), int(0.60 * w):int(0.80 * w)]
            deposits = sum(int((np.abs(view0 - np.asarray(b)).sum(axis=2) <= 40).sum()) for b in bright)
            if (seen_rooms >= 5 and seen_robots == 3 and deposits >= 20) or time.time() > deadline:
                break
        shot = SHOT_DIR / "pherocom_web_viewer.png"
        shot.write_bytes(png)
        print(f"screenshot: {shot} (WebGL renderer: {renderer})")
        colours = np.unique(img.reshape(-1, 3)[::7], axis=0)
        assert len(colours) > 50, f"page is (nearly) one colour; see {shot}"
        assert img.std() > 10, f"page is nearly uniform; see {shot}"
        assert seen_rooms >= 5, f"only {seen_rooms} of 7 room colours on screen; see {shot} (renderer {renderer})"
        assert seen_robots == 3, f"only {seen_robots} of 3 robot colours on screen; see {shot}"
        assert deposits >= 20, f"robot 0's pheromone view shows no deposits; see {shot}"
    finally:
        c.close()
