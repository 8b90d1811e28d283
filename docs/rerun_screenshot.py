"""Screenshot of a run in the Rerun web viewer (docs/rerun_view.png), headless.

The native viewer needs a GPU-capable GL; the web viewer runs in headless chromium with
the WebGL renderer (docs/design.md, "Viewing a run"). Needs Debian's ``chromium`` and the
``playwright`` Python package (not a project dependency: a documentation tool).

    python docs/rerun_screenshot.py RUN_DIR [--out docs/rerun_view.png] [--wait-s 45]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from PIL import Image

from activescout.report.rerun_view import rerun_binary, save_rrd

GRPC_PORT, WEB_PORT = 9877, 9091
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/rerun_view.png"))
    parser.add_argument("--wait-s", type=float, default=45.0)
    parser.add_argument("--width", type=int, default=1600)
    parser.add_argument("--height", type=int, default=900)
    parser.add_argument("--time-s", type=float, default=None, help="timeline position")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    rrd = save_rrd(args.run_dir, Path(tempfile.mkdtemp()) / "run.rrd")
    server = subprocess.Popen(
        [
            rerun_binary(),
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--port",
            str(GRPC_PORT),
            "--web-viewer-port",
            str(WEB_PORT),
            str(rrd),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: stopped whole in `finally`
    )
    proxy = f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{GRPC_PORT}%2Fproxy"
    url = f"http://127.0.0.1:{WEB_PORT}/?url={proxy}&renderer=webgl"
    try:
        time.sleep(3)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.goto(url)
            time.sleep(args.wait_s)
            shot = Path(tempfile.mkdtemp()) / "shot.png"
            page.screenshot(path=str(shot))
            browser.close()
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)
    image = Image.open(shot).convert("RGB")
    image.thumbnail((1200, 1200))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    image.quantize(colors=128).save(args.out, optimize=True)
    print(args.out, image.size, args.out.stat().st_size, "bytes")


if __name__ == "__main__":
    main()
