"""Check Rerun's web viewer in a real browser: run a shipped scene, serve it, screenshot it in headless Chromium.

Not part of the test suite (it takes minutes: the browser renders with a software rasteriser).

    apt-get install -y chromium chromium-driver        # Debian's packages (root)
    PYTHONPATH=$PWD python benchmarks/web_viewer_screenshot.py [--out docs/figures/web_viewer.png]

Steps: ``python -m ftcbf_mj.cli run <paper_antipodal> --out RUN`` (skip with ``--reuse`` if RUN holds a
recording), :func:`ftcbf_mj.viewer.serve_web` on free localhost ports, then chromedriver drives
headless Chromium (WebDriver over plain HTTP, no extra Python packages) to the served address and
takes a screenshot every few seconds. The picture is kept once two consecutive screenshots are
identical (loading and playback are over) and it shows colour (the agents and their paths; the
loading and welcome screens are grey). Exit code 0 if it got such a picture, 1 otherwise (the last
screenshot is still saved, with ``.failed`` before the suffix, for a look).
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from PIL import Image

from ftcbf_mj.catalog import resolve_scene
from ftcbf_mj.viewer import serve_web

REPO = Path(__file__).resolve().parents[1]
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    # WebGL through SwiftShader (CPU): the web viewer then runs on its WebGL backend
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]


class WebDriver:
    """The few W3C WebDriver calls this script needs, over plain HTTP to a local chromedriver."""

    def __init__(self, port: int):
        self.base = f"http://127.0.0.1:{port}"
        self.session = ""

    def call(self, method: str, path: str, body: object = None, timeout: float = 120.0) -> object:
        data = json.dumps(body).encode() if body is not None else None
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            return json.loads(resp.read())["value"]

    def start(self, chromium: str, args: list[str]) -> None:
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": chromium, "args": args},
            "goog:loggingPrefs": {"browser": "ALL"},
        }}}
        value = self.call("POST", "/session", caps)
        self.session = value["sessionId"]  # type: ignore[index]

    def get(self, url: str) -> None:
        self.call("POST", f"/session/{self.session}/url", {"url": url})

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("GET", f"/session/{self.session}/screenshot"))  # type: ignore[arg-type]

    def browser_log(self) -> list[dict]:
        return self.call("POST", f"/session/{self.session}/se/log", {"type": "browser"})  # type: ignore[return-value]

    def quit(self) -> None:
        if self.session:
            try:
                self.call("DELETE", f"/session/{self.session}", timeout=30)
            except (OSError, urllib.error.URLError):
                pass
            self.session = ""


def colourful_fraction(png: bytes) -> float:
    """Share of pixels with clear colour (saturation): agents, paths and plot lines, not grey UI."""
    img = Image.open(io.BytesIO(png)).convert("HSV").reduce(4)
    sat = img.getchannel("S").tobytes()
    val = img.getchannel("V").tobytes()
    n = sum(1 for s, v in zip(sat, val) if s > 80 and v > 60)
    return n / max(1, img.width * img.height)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_scene(scene: str, out: Path) -> None:
    cmd = [sys.executable, "-m", "ftcbf_mj.cli", "run", str(resolve_scene(scene)), "--out", str(out)]
    print("$", " ".join(cmd), flush=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    subprocess.run(cmd, check=True, env=env)


def capture(url: str, size: str, timeout: float, every: float) -> tuple[bytes | None, bool, list[str]]:
    """Screenshots of ``url`` until one is stable and colourful: (last png, accepted, console errors)."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    chromedriver = shutil.which("chromedriver")
    if not chromium or not chromedriver:
        raise SystemExit("needs Debian's chromium and chromium-driver: apt-get install -y chromium chromium-driver")
    profile = tempfile.mkdtemp(prefix="ftcbf-chromium-")
    port = free_port()
    driver_proc = subprocess.Popen([chromedriver, f"--port={port}"], stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL)
    driver = WebDriver(port)
    last: bytes | None = None
    previous: bytes | None = None
    accepted = False
    errors: list[str] = []
    try:
        for _ in range(50):
            try:
                driver.call("GET", "/status", timeout=5)
                break
            except (OSError, urllib.error.URLError):
                time.sleep(0.1)
        width, height = size.split("x")
        driver.start(chromium, [*CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}"])
        t0 = time.monotonic()
        driver.get(url)
        while time.monotonic() - t0 < timeout:
            time.sleep(every)
            try:
                png = driver.screenshot()
            except (OSError, urllib.error.URLError) as exc:  # the renderer is busy (software rendering)
                print(f"  {time.monotonic() - t0:6.1f} s: no screenshot yet ({exc})", flush=True)
                continue
            colour = colourful_fraction(png)
            stable = png == previous
            print(f"  {time.monotonic() - t0:6.1f} s: screenshot {len(png)} bytes, colour {colour:.2%}"
                  f"{', unchanged' if stable else ''}", flush=True)
            previous, last = png, png
            if stable and colour > 0.01:  # the welcome screen has about 0.3 %, the recording about 2 %
                accepted = True
                break
        try:
            errors = [e.get("message", "") for e in driver.browser_log() if e.get("level") == "SEVERE"]
        except (OSError, urllib.error.URLError):
            pass
    finally:
        driver.quit()
        driver_proc.terminate()
        driver_proc.wait(10)
        shutil.rmtree(profile, ignore_errors=True)
    return last, accepted, errors


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper_antipodal", help="shipped scene name or scene file")
    ap.add_argument("--run-dir", type=Path, default=Path(tempfile.gettempdir()) / "webrun")
    ap.add_argument("--reuse", action="store_true", help="reuse the recording already in --run-dir")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "figures" / "web_viewer.png")
    ap.add_argument("--size", default="1600x1000", help="browser window WIDTHxHEIGHT")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds to wait for the viewer to settle")
    ap.add_argument("--every", type=float, default=5.0, help="seconds between screenshots")
    args = ap.parse_args()

    if not (args.reuse and (args.run_dir / "recording.rrd").is_file()):
        run_scene(args.scene, args.run_dir)
    with serve_web(args.run_dir, 0, grpc_port=0) as server:
        print(server.instructions(), flush=True)
        png, accepted, errors = capture(server.url, args.size, args.timeout, args.every)
    for message in errors[:10]:
        print("browser error:", message[:300])
    if png is None:
        print("no screenshot at all: the page never rendered", file=sys.stderr)
        return 1
    out = args.out if accepted else args.out.with_suffix(".failed" + args.out.suffix)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(png)
    print(("saved " if accepted else "did not settle on a coloured picture; last screenshot: ") + str(out))
    return 0 if accepted else 1


if __name__ == "__main__":
    sys.exit(main())
