"""A Rerun viewer for a run: whether one listens at a URL, whether a window can open here,
and starting one that listens on this machine only. Rerun's SDK is not imported here."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Mapping
from typing import IO
from urllib.parse import urlparse

from segway_mj.errors import RerunUnavailable

DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
VIEWER_HOST = "127.0.0.1"  # a spawned viewer listens here only (Rerun's own default: 0.0.0.0)
VIEWER_START_S = 20.0  # how long a spawned viewer may take to listen
VIEWER_GRACE_S = 1.0  # it listens before it opens its window: time for that to fail


def reachable(url: str, timeout: float = 0.5) -> bool:
    """Whether something accepts TCP connections at the URL's host and port."""
    parsed = urlparse(url)
    try:
        with socket.create_connection(
            (parsed.hostname or "127.0.0.1", parsed.port or 9876), timeout=timeout
        ):
            return True
    except OSError:
        return False


def _unix_answers(path: str) -> bool:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        try:
            s.connect(path)
            return True
        except OSError:
            return False


def _x_problem(display: str) -> str | None:
    """Why no X server answers at ``display`` (``[HOST]:N[.S]``), or None if one does."""
    m = re.fullmatch(r"(?P<host>.*):(?P<n>\d+)(?:\.\d+)?", display)
    if m is None:
        return f"DISPLAY={display} is not [HOST]:N"
    host, n = m["host"], int(m["n"])
    if host.startswith("/"):  # macOS XQuartz: DISPLAY is the socket's path
        return None if _unix_answers(display) else f"DISPLAY={display}: no X server there"
    if host in ("", "unix"):
        path = f"/tmp/.X11-unix/X{n}"
        # Linux X servers also listen in the abstract namespace, which Xlib tries first.
        if _unix_answers("\0" + path) or _unix_answers(path):
            return None
        return f"DISPLAY={display}: no X server at {path}"
    if reachable(f"x11://{host.removeprefix('tcp/')}:{6000 + n}"):
        return None
    return f"DISPLAY={display}: no X server at {host}:{6000 + n}"


def display_problem(env: Mapping[str, str] | None = None) -> str | None:
    """Why no window can be opened here, or None if an X server or a Wayland compositor answers.

    Connecting to the display's socket takes a millisecond; a viewer started without one
    fails only after its own start-up, and Rerun's ``spawn`` then waits for it in vain.
    """
    env = os.environ if env is None else env
    x, wayland = env.get("DISPLAY", ""), env.get("WAYLAND_DISPLAY", "")
    if not x and not wayland:
        return "DISPLAY and WAYLAND_DISPLAY are not set"
    problems = []
    if wayland:  # the viewer's window library tries Wayland first, then X
        path = os.path.join(env.get("XDG_RUNTIME_DIR", ""), wayland)  # an absolute name wins
        if _unix_answers(path):
            return None
        problems.append(f"WAYLAND_DISPLAY={wayland}: no compositor at {path}")
    if x:
        problem = _x_problem(x)
        if problem is None:
            return None
        problems.append(problem)
    return "; ".join(problems)


def viewer_binary() -> str:
    """The Rerun viewer's executable: the one in rerun-sdk's wheel, else ``rerun`` on PATH."""
    try:
        import rerun_cli

        exe = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
        if os.access(exe, os.X_OK):
            return exe
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise RerunUnavailable("no Rerun viewer executable (pip install rerun-sdk)")
    return found


def _exit_reason(proc: subprocess.Popen[bytes], log: IO[bytes]) -> str:
    """The viewer's exit code and its last error line, from the log it wrote."""
    log.seek(0)
    lines = re.sub(rb"\x1b\[[0-9;]*m", b"", log.read()).decode(errors="replace").splitlines()
    errors = [line for line in lines if "error" in line.lower()]
    last = (errors or lines or ["no output"])[-1].strip()
    return f"exit code {proc.returncode}: {last[:200]}"


def spawn_viewer(url: str, *, timeout: float = VIEWER_START_S) -> subprocess.Popen[bytes]:
    """Start a Rerun viewer listening on 127.0.0.1 at ``url``'s port; return once it accepts
    connections and has kept running while it opened its window.

    The viewer runs in a session of its own, so it stays open after the run (and a Ctrl-C of
    the run does not close it). ``rr.spawn`` cannot be told a bind address (its viewer
    listens on every interface), hence the executable is started here. Raises
    ``RerunUnavailable`` with the reason if the viewer exits or never listens.
    """
    port = urlparse(url).port or 9876
    log = tempfile.TemporaryFile()  # the viewer's chatter: read only to say why it failed
    cmd = [viewer_binary(), "--bind", VIEWER_HOST, "--port", str(port), "--expect-data-soon"]
    proc = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=log,
        env={**os.environ, "RERUN_APP_ONLY": "true"},  # as rr.spawn: no analytics prompt
        start_new_session=True,
    )
    deadline = time.monotonic() + timeout
    try:
        while not reachable(url, timeout=0.2):
            if proc.poll() is not None:
                raise RerunUnavailable(f"the Rerun viewer exited ({_exit_reason(proc, log)})")
            if time.monotonic() > deadline:
                proc.kill()
                proc.wait()
                raise RerunUnavailable(f"the Rerun viewer did not listen at {url} in {timeout:g} s")
            time.sleep(0.05)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=VIEWER_GRACE_S)
            raise RerunUnavailable(f"the Rerun viewer exited ({_exit_reason(proc, log)})")
    finally:
        log.close()  # the viewer keeps its own handle to the (unnamed) file
    return proc
