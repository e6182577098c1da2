"""What the property tests share: the tallies docs/reliability.md cites, output validity, sockets,
small filesystems and the command line run in-process or as a real process.

The tallies (cases fuzzed, signals sent, faults injected, outputs checked and lost) are
printed at the end of every pytest session (``conftest.py``) and kept in pytest's cache
(``.pytest_cache/v/segway-mj/reliability``), so a full run gives the figures of docs/reliability.md.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "RUST_LOG": "off"}
ENV.pop("DISPLAY", None)
ENV.pop("WAYLAND_DISPLAY", None)
CLI = [sys.executable, "-m", "segway_mj.cli"]

TALLY: Counter[str] = Counter()
TALLY_ORDER = ("cases fuzzed", "signals sent", "faults injected", "outputs checked", "outputs lost")


def tally(kind: str, n: int = 1) -> None:
    assert kind in TALLY_ORDER, kind
    TALLY[kind] += n


# ---------------------------------------------------------------- outputs


def _png_problem(path: Path) -> str | None:
    data = path.read_bytes()
    if not data.startswith(b"\x89PNG\r\n\x1a\n") or not data.endswith(b"IEND\xaeB`\x82"):
        return "not a whole PNG (signature or IEND chunk missing)"
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.load()  # decodes every row: a truncated image raises here
    except Exception as exc:
        return f"PNG does not decode: {exc}"
    return None


def output_problem(path: Path) -> str | None:
    """Why ``path``, a finished output of this tool, is not valid (None: it is)."""
    suffix = path.suffix
    try:
        if suffix == ".partial":
            return "a partial file left behind"
        if suffix == ".mcap":
            from segway_mj.logs.mcap.read import read_log

            _, meta = read_log(path)
            if "recovered" in meta:  # a recover output: finished, read back as any log
                return None
            status = meta.get("run", {}).get("status")
            if status not in ("completed", "diverged", "interrupted", "error"):
                return f"MCAP run status {status!r}"
            return None
        if suffix == ".parquet":
            import pyarrow.parquet as pq

            pq.read_table(path)
            return None
        if suffix == ".png":
            return _png_problem(path)
        if suffix == ".rrd":
            return None if path.stat().st_size > 0 else "an empty recording"
        return None if path.stat().st_size > 0 else "an empty file"
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"


def check_outputs(paths: Sequence[Path]) -> list[str]:
    """Validate every finished output; tallies them, and the lost (invalid) ones."""
    problems = []
    for p in paths:
        tally("outputs checked")
        why = output_problem(p)
        if why is not None:
            tally("outputs lost")
            problems.append(f"{p}: {why}")
    return problems


def partials(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(".partial")]


def snapshot(folder: Path) -> dict[Path, tuple[int, int, int]]:
    """Every entry under ``folder``: (file type, size, mtime_ns); not following links."""
    out = {}
    for p in [folder, *folder.rglob("*")]:
        with contextlib.suppress(OSError):
            st = os.lstat(p)
            out[p] = (stat.S_IFMT(st.st_mode), st.st_size, st.st_mtime_ns)
    return out


# ---------------------------------------------------------------- stderr


PROGRESS = re.compile(r"^\r?\[[#-]+\] ")
# What the first command after an install, an upgrade or a source change says while numba
# compiles the laws (and once it has): a notice, not an error.
COMPILE_NOTICE = re.compile(r"^segway-mj: (compiling the laws for this machine|compiled in )")


def error_lines(err: str) -> list[str]:
    """stderr without warnings, the compile notice and progress-bar lines: what must be at
    most one error."""
    return [
        line
        for line in err.replace("\r", "\n").splitlines()
        if line.strip()
        and not line.startswith("segway-mj: warning:")
        and not PROGRESS.match(line)
        and not COMPILE_NOTICE.match(line)
    ]


def assert_clean_stderr(code: int, err: str) -> None:
    """No traceback; exit 2 is one error line, exit 0/1 none."""
    assert "Traceback" not in err, err
    lines = error_lines(err)
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("segway-mj: error: "), err
    else:
        assert lines == [], err


# ---------------------------------------------------------------- processes


def cli_in_process(argv: Sequence[str]) -> int:
    """``segway_mj.cli.main(argv)``, with argparse's exits taken as exit codes."""
    from segway_mj.cli import main

    try:
        return main(list(argv))
    except SystemExit as exc:
        assert isinstance(exc.code, int), exc.code
        return exc.code


# A loaded machine (both cores busy, load average 5): how long a child may take to get going
# (a CLI process's start, numba loading or compiling its code included) and to finish.
START_S = 300.0
FINISH_S = 600.0

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def stop_signals_default(ignore: Iterable[int] = ()) -> Callable[[], None]:
    """A ``preexec_fn`` that sets the child's SIGINT, SIGTERM and SIGHUP to their default
    action (unblocked), those in ``ignore`` to ignored, before it execs.

    A child inherits an ignored signal through fork and exec, and ``subprocess`` does not
    reset it: started from a shell that ignores SIGINT (``trap "" INT``, a background job
    of a script), Python would not install its KeyboardInterrupt handler, ``signals.install``
    would leave SIGINT ignored, and a test sending SIGINT would see the work go on. Every
    child a test signals is started with this, so that what it gets is what the test says.
    """
    ignored = frozenset(int(s) for s in ignore)
    assert ignored <= set(STOP_SIGNALS), ignored

    def preexec() -> None:
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN if sig in ignored else signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)

    return preexec


def popen(argv: Sequence[str | Path], **kwargs: Any) -> subprocess.Popen[Any]:
    """``subprocess.Popen`` with the stop signals at their defaults in the child (unless a
    ``preexec_fn`` is given, e.g. ``stop_signals_default(ignore=[SIGHUP])``)."""
    kwargs.setdefault("preexec_fn", stop_signals_default())
    return subprocess.Popen([str(a) for a in argv], **kwargs)


def cli_process(*argv: str | Path, cwd: Path | None = None, **kwargs: Any) -> subprocess.Popen[str]:
    """``segway-mj ARGV`` as a real process, its stop signals at their defaults."""
    return popen(
        [*CLI, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=cwd,
        **kwargs,
    )


def wait_for(
    ready: Callable[[], Any],
    what: str,
    proc: subprocess.Popen[Any] | None = None,
    timeout: float = START_S,
    poll: float = 0.01,
) -> Any:
    """Poll until ``ready()`` is true (returned); fails with ``what`` after ``timeout`` s,
    or at once if ``proc`` exits first (with its output)."""
    deadline = time.monotonic() + timeout
    while True:
        got = ready()
        if got:
            return got
        if proc is not None and proc.poll() is not None:
            raise AssertionError(
                f"{what}: the process exited first ({proc.returncode})\n{_rest(proc)}"
            )
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout:.0f} s")
        time.sleep(poll)


def _rest(proc: subprocess.Popen[Any]) -> str:
    """What an exited child left on its stdout and stderr."""
    try:
        out, err = proc.communicate(timeout=60)
    except (ValueError, OSError, subprocess.TimeoutExpired) as exc:
        return f"(its output unread: {exc})"
    return f"stdout: {out!r}\nstderr: {err!r}"


def read_line(proc: subprocess.Popen[str], timeout: float = START_S) -> str:
    """The first line the child prints (what it says when it is ready), within ``timeout``
    (the first only: a line already buffered would not wake the selector)."""
    import selectors

    assert proc.stdout is not None
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        if not sel.select(timeout):
            raise AssertionError(f"no line from the child within {timeout:.0f} s")
    return proc.stdout.readline()


def catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (its SigCgt mask, /proc)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    m = re.search(r"^SigCgt:\s*([0-9a-f]+)$", status, re.MULTILINE)
    return bool(m and int(m[1], 16) >> (sig - 1) & 1)


def children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (from /proc)."""
    parent: dict[int, int] = {}
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
                parent[int(proc.name)] = int(fields[1])
    out, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        frontier += kids
    return out


# ---------------------------------------------------------------- sockets


def _address(hex_addr: str) -> tuple[str, int]:
    host, port = hex_addr.split(":")
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        return socket.inet_ntop(socket.AF_INET, raw[::-1]), int(port, 16)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
    return socket.inet_ntop(socket.AF_INET6, words), int(port, 16)


def listening(pid: int) -> list[tuple[str, str, int]]:
    """(protocol, address, port) of every TCP socket ``pid`` listens on and every UDP
    socket it has bound (what ``ss -ltnup`` shows for it)."""
    inodes = set()
    with contextlib.suppress(OSError):
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            with contextlib.suppress(OSError):
                m = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(fd))
                if m:
                    inodes.add(m[1])
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/net/{proto}").read_text().splitlines()[1:]:
                f = line.split()
                if f[9] in inodes and f[3] == ("0A" if proto.startswith("tcp") else "07"):
                    out.append((proto, *_address(f[1])))
    return out


LOOPBACK = ("127.0.0.1", "::1", "::ffff:127.0.0.1")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ---------------------------------------------------------------- filesystems


def need_root_mount() -> None:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")


@contextlib.contextmanager
def tmpfs(where: Path, size: str = "1m") -> Iterator[Path]:
    """A real small filesystem at ``where`` (root only; skips elsewhere)."""
    need_root_mount()
    where.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def remount(where: Path, mode: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["mount", "-o", f"remount,{mode}", str(where)], capture_output=True, text=True
    )


def kill_quietly(proc: subprocess.Popen[Any], sig: int = signal.SIGKILL) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=30)
