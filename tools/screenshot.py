"""Render a Rerun recording to PNG headlessly: python tools/screenshot.py RUN.rrd OUT.png

Needs a Vulkan driver (Debian: mesa-vulkan-drivers). Starts the viewer binary headless, opens
the recording, waits until it has loaded, moves the time cursor to the end and saves a shot.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import rerun_cli
from rerun.experimental import ViewerClient


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--size", default="1600x1000")
    ap.add_argument("--port", type=int, default=9881)
    ap.add_argument("--time", type=float, help="time cursor, s (default: the end)")
    args = ap.parse_args(argv)
    binary = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")  # not the wrapper script
    viewer = subprocess.Popen(
        [
            binary,
            "--headless",
            "--bind",
            "127.0.0.1",  # the viewer's own default is every interface
            "--renderer",
            "vulkan",
            "--window-size",
            args.size,
            "--port",
            str(args.port),
            "--hide-welcome-screen",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, RUST_LOG="error"),  # also keeps notifications off the picture
    )
    try:
        url = f"rerun+http://127.0.0.1:{args.port}/proxy"
        deadline = time.monotonic() + 30.0
        while True:
            try:
                client = ViewerClient.connect(url)
                client.get_state()
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        client.open(str(args.rrd.resolve()))
        while client.get_state().loading:
            time.sleep(0.1)
        if args.time is not None:
            client.set_time("sim_time", duration=args.time, play_state="paused")
        else:
            client.set_time("sim_time", duration=1e6, play_state="paused")
        time.sleep(1.5)  # lazily fetched chunks arrive and the plots settle
        client.save_screenshot(str(args.png))
    finally:
        viewer.terminate()
        viewer.wait(timeout=20)
    print(f"saved {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
