"""Screenshots of a recording in Rerun's own web viewer, rendered by headless Chromium.

    python scripts/screenshot.py RUN.rrd [-o OUT.png] [--size 1600x900] [--timeout 180]

Serves RUN.rrd with ``rerun --serve-web`` on loopback, opens the viewer page in Debian's
``chromium`` (software rendering, flags found to work here) driven by Playwright over CDP, and
screenshots it once the viewer has left its loading page and the picture has stopped changing.
``looks_rendered`` then checks that the page shows a recording, not a blank, loading or error
page. Exit 0 when it does, 1 when it does not, 2 when chromium, rerun or playwright is missing.
(Chromium's own ``--screenshot`` fires at the load event, before the wasm viewer has drawn.)
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

import numpy as np

CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listens on port {port} after {timeout:.0f} s")


def looks_rendered(png: Path) -> tuple[bool, str]:
    """A loaded viewer draws plots and the arm: many saturated colours spread over the page.

    The loading page, an error page or a blank one is a near-uniform dark image.
    """
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    mx, mn = img.max(axis=2), img.min(axis=2)
    saturated = ((mx - mn) > 60) & (mx > 90)
    colours = len(np.unique((img[::2, ::2] // 16).reshape(-1, 3), axis=0))
    h, w = saturated.shape
    cells = [
        saturated[i * h // 3 : (i + 1) * h // 3, j * w // 4 : (j + 1) * w // 4].mean()
        for i in range(3)
        for j in range(4)
    ]
    busy = sum(c > 0.001 for c in cells)
    frac = float(saturated.mean())
    ok = frac > 0.003 and colours > 40 and busy >= 6
    return ok, f"saturated {100 * frac:.2f}% of pixels, in {busy}/12 cells; {colours} colours"


def _capture(browser: str, url: str, out: Path, size: str, timeout: float) -> None:
    from playwright.sync_api import sync_playwright

    w, h = (int(v) for v in size.split("x"))
    deadline = time.monotonic() + timeout
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=browser, args=CHROMIUM_FLAGS, headless=True)
        try:
            page = b.new_page(viewport={"width": w, "height": h})
            page.goto(url, wait_until="load", timeout=timeout * 1000)
            page.wait_for_selector("canvas", timeout=timeout * 1000)
            previous = None
            while time.monotonic() < deadline:  # wait for the wasm viewer to draw, then settle
                time.sleep(3)
                shot = page.screenshot(path=str(out))
                if shot == previous and looks_rendered(out)[0]:
                    break
                previous = shot
        finally:
            b.close()


def screenshot(rrd: Path, out: Path, size: str = "1600x900", timeout: float = 180) -> Path:
    browser = chromium()
    if browser is None:
        raise FileNotFoundError("chromium is not installed (apt-get install chromium)")
    rerun = shutil.which("rerun")
    if rerun is None:
        raise FileNotFoundError("the rerun CLI is not on PATH (pip install rerun-sdk)")
    try:
        import playwright  # noqa: F401
    except ImportError:
        raise FileNotFoundError("playwright is not installed (pip install playwright)") from None
    web, grpc = _free_port(), _free_port()
    env = dict(os.environ, RERUN_ANALYTICS="0")
    server = subprocess.Popen(
        [
            rerun,
            "--serve-web",
            str(rrd),
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(web),
            "--port",
            str(grpc),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    try:
        _wait_port(web, 60)
        _wait_port(grpc, 60)
        url = f"http://127.0.0.1:{web}/?url=" + urllib.parse.quote(
            f"rerun+http://127.0.0.1:{grpc}/proxy", safe=""
        )
        out.parent.mkdir(parents=True, exist_ok=True)
        _capture(browser, url, out, size, timeout)
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rrd", type=Path)
    parser.add_argument("-o", "--out", type=Path)
    parser.add_argument("--size", default="1600x900")
    parser.add_argument("--timeout", type=float, default=180, help="seconds")
    args = parser.parse_args(argv)
    if not args.rrd.is_file():
        print(f"screenshot: {args.rrd}: no such file", file=sys.stderr)
        return 2
    out = args.out or args.rrd.with_suffix(".png")
    try:
        screenshot(args.rrd, out, args.size, args.timeout)
    except FileNotFoundError as exc:
        print(f"screenshot: {exc}", file=sys.stderr)
        return 2
    ok, why = looks_rendered(out)
    print(f"{out}: {'rendered' if ok else 'NOT rendered'} ({why})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
