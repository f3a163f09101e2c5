"""A real headless Chromium (Debian's ``chromium`` + ``chromium-driver``) driven by selenium,
and ``sqgrasp serve`` as a process: what the browser tests share."""

from __future__ import annotations

import io
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
BIN = Path(sys.executable).parent / "sqgrasp"
# Flags that work in a container as root with no GPU and no network; swiftshader gives WebGL.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--window-size=1100,800",
)


def require_chromium() -> None:
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        pytest.fail(
            "Debian chromium and chromium-driver are needed: scripts/bootstrap.sh --test "
            "installs them"
        )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def upload_mesh(
    c: httpx.Client, path: Path, name: str | None = None, **form: str
) -> dict[str, Any]:
    """POST the mesh file at ``path`` to ``c``'s /v1/meshes (as ``name``, default its own,
    with the form fields given: scale, up_axis) and return the mesh record; asserts 201."""
    up = c.post("/v1/meshes", files={"file": (name or path.name, path.read_bytes())}, data=form)
    assert up.status_code == 201, up.text
    record: dict[str, Any] = up.json()
    return record


@contextmanager
def chromium(extra_flags: tuple[str, ...] = ()) -> Iterator[object]:
    """A selenium WebDriver on a fresh profile (removed afterwards); ``extra_flags`` are added
    to CHROMIUM_FLAGS."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    require_chromium()
    with tempfile.TemporaryDirectory(prefix="sqgrasp-chromium-") as profile:
        options = webdriver.ChromeOptions()
        options.binary_location = str(CHROMIUM)
        for flag in (*CHROMIUM_FLAGS, *extra_flags, f"--user-data-dir={profile}"):
            options.add_argument(flag)
        driver = webdriver.Chrome(options=options, service=Service(str(CHROMEDRIVER)))
        driver.set_page_load_timeout(60)
        driver.set_script_timeout(60)
        try:
            yield driver
        finally:
            driver.quit()


@dataclass(frozen=True)
class Server:
    http: str  # http://127.0.0.1:port
    grpc: str  # 127.0.0.1:port
    log: Path


def serve_argv(store: Path, http: int, grpc_port: int) -> list[str]:
    """``sqgrasp serve`` on the embedded store at ``store``, loopback only."""
    return [
        str(BIN),
        "serve",
        "--store",
        str(store),
        "--host",
        "127.0.0.1",
        "--http-port",
        str(http),
        "--grpc-port",
        str(grpc_port),
    ]


@contextmanager
def serve(store: Path, log: Path, timeout_s: float = 60.0) -> Iterator[Server]:
    """``sqgrasp serve`` (all services, embedded store) on free loopback ports."""
    http, grpc_port = free_port(), free_port()
    with log.open("wb") as out:
        proc = subprocess.Popen(
            serve_argv(store, http, grpc_port),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        url = f"http://127.0.0.1:{http}"
        deadline = time.monotonic() + timeout_s
        while True:
            assert proc.poll() is None, log.read_text()
            try:
                if httpx.get(f"{url}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        yield Server(url, f"127.0.0.1:{grpc_port}", log)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def wait_for(driver: object, script: str, timeout_s: float = 60.0, what: str = "") -> object:
    """Poll ``return <script>`` in the page until it is truthy; its value."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = driver.execute_script(f"return {script};")  # type: ignore[attr-defined]
        if value:
            return value
        if time.monotonic() > deadline:
            state = driver.execute_script(
                "return window.sqgraspViewer && window.sqgraspViewer.state;"
            )  # type: ignore[attr-defined]
            raise AssertionError(f"timed out waiting for {what or script}; viewer state {state}")
        time.sleep(0.2)


def canvas_pixels(driver: object) -> np.ndarray:
    """The page's screenshot cropped to the viewer canvas: (h, w, 3) uint8."""
    from PIL import Image

    png = driver.get_screenshot_as_png()  # type: ignore[attr-defined]
    rect = driver.execute_script(  # type: ignore[attr-defined]
        "const r = document.getElementById('view').getBoundingClientRect();"
        "return [r.left, r.top, r.width, r.height, window.devicePixelRatio];"
    )
    left, top, width, height, ratio = (float(v) for v in rect)
    img = Image.open(io.BytesIO(png)).convert("RGB")
    box = tuple(int(round(v * ratio)) for v in (left, top, left + width, top + height))
    return np.asarray(img.crop(box))


def count_colour(pixels: np.ndarray, rgb: list[int], tol: int = 2) -> int:
    """Pixels within ``tol`` of ``rgb`` in every channel."""
    return int((np.abs(pixels.astype(int) - np.asarray(rgb)) <= tol).all(axis=-1).sum())
