"""Screenshot of the Rerun web viewer showing a dogma-bench recording (makes docs/viewer.png).

    .venv/bin/python docs/tools/viewer_screenshot.py /tmp/full-pred.rrd --out docs/viewer.png

Make the recording first, e.g.

    .venv/bin/dogma-bench view /tmp/benchmark-small.zarr --sequence <test id> \
        --predictions /tmp/naive-test.zarr --out /tmp/full-pred.rrd

What it does: serves the recording with `rerun --serve-web` (the web viewer bundled with
rerun-sdk, on free local ports), opens it in headless Chromium through selenium with WebGL on
SwiftShader (no GPU needed), waits for the data to load,
leaves the time cursor where the viewer puts it (the last frame; clicks on the time ruler and
arrow keys did not seek it in this set-up), and saves a PNG (colour-quantised if it is too large).

Needs: rerun-sdk (the `rerun` CLI next to this Python), selenium, Pillow, and Debian's
`chromium` and `chromium-driver` (/usr/bin/chromium, /usr/bin/chromedriver).
"""

from __future__ import annotations

import argparse
import io
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
CHROME_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-dev-shm-usage",
    # WebGL2 in software: ANGLE on SwiftShader
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--enable-webgl",
    "--hide-scrollbars",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_http(url: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            urllib.request.urlopen(url, timeout=2).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rrd", type=Path, help="recording to show (.rrd)")
    p.add_argument("--out", type=Path, default=Path("docs/viewer.png"))
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=900)
    p.add_argument("--wait", type=float, default=180.0, help="longest wait for the viewer to load the data (s)")
    p.add_argument("--max-bytes", type=int, default=1_400_000, help="quantise colours above this size")
    p.add_argument("--renderer", default="webgl", choices=("webgl", "webgpu"))
    args = p.parse_args(argv)

    if not args.rrd.exists():
        p.error(f"{args.rrd} does not exist")
    rerun = Path(sys.executable).with_name("rerun")
    web_port, grpc_port = _free_port(), _free_port()
    server = subprocess.Popen(
        [str(rerun), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port),
         "--port", str(grpc_port), "-j", "1", str(args.rrd)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)  # .venv/bin/rerun is a wrapper that spawns the real binary: stop the group
    driver = None
    try:
        _wait_http(f"http://127.0.0.1:{web_port}/", 30)

        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        options = webdriver.ChromeOptions()
        for flag in CHROME_FLAGS:
            options.add_argument(flag)
        options.add_argument(f"--window-size={args.width},{args.height}")
        options.add_argument(f"--user-data-dir={tempfile.mkdtemp(prefix='viewer-shot-chromium-')}")
        options.binary_location = CHROMIUM
        driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
        # make the page itself (not the window) width x height
        driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                               {"width": args.width, "height": args.height, "deviceScaleFactor": 1,
                                "mobile": False})

        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        driver.get(f"http://127.0.0.1:{web_port}/?url={source}&renderer={args.renderer}")
        _wait_loaded(driver, args.wait)

        w, h = driver.execute_script("return [window.innerWidth, window.innerHeight]")
        # park the mouse on an empty spot of the top bar so no tooltip or hover highlight shows
        _park(driver, int(0.25 * w), 16)
        time.sleep(4)

        png = _screenshot(driver)
    finally:
        if driver is not None:
            driver.quit()
        _stop_group(server)

    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    buf = io.BytesIO()
    img.save(buf, "PNG", optimize=True)
    if buf.tell() > args.max_bytes:
        buf = io.BytesIO()
        img.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) \
            .save(buf, "PNG", optimize=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(buf.getvalue())
    print(f"wrote {args.out} ({img.width}x{img.height}, {buf.tell() / 1e6:.2f} MB)")
    return 0


def _park(driver, x: int, y: int) -> None:
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    actions = ActionBuilder(driver)
    actions.pointer_action.move_to_location(x, y)
    actions.perform()


def _stop_group(proc: subprocess.Popen) -> None:
    for sig in (signal.SIGINT, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(10)
            time.sleep(1)  # let the child binary go too
        except subprocess.TimeoutExpired:
            pass


def _screenshot(driver, tries: int = 6) -> bytes:
    """PNG of the page; chromedriver gives up after 10 s when the page's main thread is busy."""
    from selenium.common.exceptions import TimeoutException

    for _ in range(tries):
        try:
            return driver.get_screenshot_as_png()
        except TimeoutException:
            time.sleep(2)
    raise RuntimeError("the page did not answer a screenshot request")


def _wait_loaded(driver, max_wait: float, poll: float = 5.0) -> None:
    """Wait until the recording has streamed in: the selection panel on the right (recording size,
    rows, duration) stops changing over two polls, or max_wait seconds pass."""
    from PIL import Image, ImageChops

    start, last, same = time.monotonic(), None, 0
    while time.monotonic() - start < max_wait:
        time.sleep(poll)
        try:
            img = Image.open(io.BytesIO(_screenshot(driver, tries=1))).convert("RGB")
        except RuntimeError:  # renderer too busy ingesting data to answer: still loading
            same, last = 0, None
            continue
        w, h = img.size
        crop = img.crop((int(w * 0.81), int(h * 0.10), w, int(h * 0.55)))
        if last is not None and ImageChops.difference(crop, last).getbbox() is None:
            same += 1
            if same >= 2:
                print(f"loaded after {time.monotonic() - start:.0f} s")
                return
        else:
            same = 0
        last = crop
    print(f"gave up waiting for the load to settle after {max_wait:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    raise SystemExit(main())
