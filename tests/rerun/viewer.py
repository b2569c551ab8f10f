"""The real Rerun web viewer in headless Chromium: `rerun --serve-web` (the rerun-sdk wheel's own
binary) serves a recording; Debian's Chromium, driven through chromedriver with software WebGL2
(SwiftShader), opens it at a given window size; a screenshot is taken once the viewer has drawn
the recording's series and stopped changing."""

from __future__ import annotations

import io
import shutil
import subprocess
import time
import urllib.parse
from pathlib import Path

import numpy as np
from PIL import Image

from conftest import free_port, rerun_bin, wait_port
from seasim_process import stop_process


class WebViewer:
    """`rerun --serve-web FILE`: the web viewer on one loopback port, its gRPC server on another."""

    def __init__(self, rrd: Path) -> None:
        self.http_port = free_port()
        self.grpc_port = free_port()
        self.proc = subprocess.Popen(
            [str(rerun_bin()), "--serve-web", "--bind", "127.0.0.1",
             "--web-viewer-port", str(self.http_port), "--port", str(self.grpc_port), str(rrd)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wait_port(self.http_port, 60)
        wait_port(self.grpc_port, 60)

    @property
    def url(self) -> str:
        grpc = f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"
        return f"http://127.0.0.1:{self.http_port}/?url={urllib.parse.quote(grpc, safe='')}"

    def stop(self) -> None:
        stop_process(self.proc, timeout=30)


def chromium(width: int, height: int):
    """Headless Chromium with software WebGL2, its window `width` x `height` CSS pixels."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--hide-scrollbars",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
                f"--window-size={width},{height}", "--force-device-scale-factor=1"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver") or "/usr/bin/chromedriver"),
                              options=opts)
    # The page's viewport itself is `width` x `height`, whatever the window's frame takes.
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                           {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
    return driver


def color_pixels(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 12) -> int:
    """Pixels within `tol` of `rgb` on every channel."""
    d = np.abs(img[:, :, :3].astype(int) - np.array(rgb)[None, None, :])
    return int(np.count_nonzero(d.max(axis=2) <= tol))


def shoot(driver, url: str, out: Path, colors: dict[str, tuple[int, int, int]],
          timeout: float = 240.0, min_pixels: int = 150, left: float = 1.0) -> dict[str, int]:
    """Open `url`, wait until every colour of `colors` covers at least `min_pixels` pixels of the
    left `left` of the page and two screenshots 3 s apart agree on those counts within 2 %, then
    write the last screenshot to `out`. Returns the pixel count of each colour; raises
    TimeoutError (with the last counts, and the screenshot written) if the viewer never got
    there."""
    driver.get(url)
    deadline = time.time() + timeout
    last: dict[str, int] | None = None
    counts: dict[str, int] = {}
    png = b""
    while time.time() < deadline:
        time.sleep(3)
        png = driver.get_screenshot_as_png()
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
        img = img[:, : int(img.shape[1] * left)]
        counts = {k: color_pixels(img, c) for k, c in colors.items()}
        drawn = all(n >= min_pixels for n in counts.values())
        stable = last is not None and all(
            abs(counts[k] - last[k]) <= 0.02 * max(counts[k], 1) for k in counts)
        if drawn and stable:
            out.write_bytes(png)
            return counts
        last = counts
    out.write_bytes(png)
    raise TimeoutError(f"the viewer did not draw {sorted(colors)} by {timeout} s: {counts}; see {out}")
