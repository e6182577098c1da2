"""SIGTERM and SIGHUP stop a run as Ctrl-C does: status ``interrupted``, log finished.

A real ``segway-mj run`` in a subprocess gets the real signal while it simulates: to its
own process, to its whole process group (the MCAP writer included), or from ``timeout``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from segway_mj.mcap_log import read_log

ROOT = Path(__file__).resolve().parent.parent
RUN = [sys.executable, "-m", "segway_mj.cli", "run", "paper-fig2", "--set", "duration_s=36000"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def start(log: Path, *extra: str, **popen: object) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*RUN, "--mcap", str(log), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        **popen,  # type: ignore[call-overload]
    )


def wait_until_running(proc: subprocess.Popen[str], log: Path) -> None:
    """Until the writer has flushed a few simulated seconds: the run is in progress."""
    deadline = time.monotonic() + 60
    while not (log.exists() and log.stat().st_size > 150_000):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run never got going"
        time.sleep(0.02)


def assert_interrupted(proc: subprocess.Popen[str], log: Path, signum: int) -> None:
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, (proc.returncode, err)
    assert "Traceback" not in err
    assert err.splitlines() == [
        f"segway-mj: interrupted ({signal.Signals(signum).name}); logs written so far are finished"
    ]
    cols, meta = read_log(log)  # the normal reader: the file is finished
    assert meta["run"]["status"] == "interrupted"
    assert len(cols["t"]) >= 1000  # at least the second flushed before the signal


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
@pytest.mark.parametrize("hook", ["loop", "callback"])
def test_a_stop_signal_to_the_run_finishes_its_log(
    sig: signal.Signals, hook: str, tmp_path: Path
) -> None:
    log = tmp_path / "run.mcap"
    proc = start(log, "--hook", hook)
    wait_until_running(proc, log)
    os.kill(proc.pid, sig)
    assert_interrupted(proc, log, sig)


def test_sigterm_to_the_whole_process_group(tmp_path: Path) -> None:
    """What systemd, Docker and CI runners do: the writer process gets it too."""
    log = tmp_path / "run.mcap"
    proc = start(log, start_new_session=True)
    wait_until_running(proc, log)
    os.killpg(proc.pid, signal.SIGTERM)
    assert_interrupted(proc, log, signal.SIGTERM)


def test_timeout_minus_s_term(tmp_path: Path) -> None:
    exe = shutil.which("timeout")
    if exe is None:
        pytest.skip("coreutils' timeout is not installed")
    log = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        [exe, "--preserve-status", "-s", "TERM", "15", *RUN, "--mcap", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    wait_until_running(
        proc, log
    )  # timeout fires 15 s after the start, well into the run (a loaded machine starts slowly)
    assert_interrupted(proc, log, signal.SIGTERM)


def test_nohup_keeps_sighup_ignored(tmp_path: Path) -> None:
    """A run started with SIGHUP ignored (``nohup``) goes on when the terminal closes."""
    log = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        [*RUN[:-1], "duration_s=4", "--mcap", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN),
    )
    wait_until_running(proc, log)
    os.kill(proc.pid, signal.SIGHUP)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err  # 4 s are too short to settle: [expect] missed, no signal
    cols, meta = read_log(log)
    assert meta["run"]["status"] == "completed" and len(cols["t"]) == 4000


GC_CALLBACK = """
import gc, sys, time, weakref
from segway_mj import signals

signals.install()


class Node:
    pass


def slow_callback(_ref):
    print("in-callback", flush=True)
    time.sleep(30)  # the signal comes now, inside the collector's callback


try:
    a, b = Node(), Node()
    a.other, b.other = b, a  # a cycle: only the collector frees it
    keep = weakref.ref(a, slow_callback)
    del a, b
    gc.collect()
    for _ in range(500):  # the work goes on after the collection
        time.sleep(0.01)
    print("went on", flush=True)
    sys.exit(0)
except signals.Interrupted as exc:
    print("interrupted", flush=True)
    sys.exit(signals.exit_code(exc)[0])
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_inside_a_garbage_collector_callback_still_stops(signum: int) -> None:
    # Python drops an exception raised in a weakref callback ("Exception ignored"): the
    # stop must be delivered again and raised where the collector was running.
    proc = subprocess.Popen(
        [sys.executable, "-c", GC_CALLBACK],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "in-callback"
    os.kill(proc.pid, signum)
    out, err = proc.communicate(timeout=20)
    assert "Exception ignored" not in err, err
    assert out.split() == ["interrupted"], (out, err)
    assert proc.returncode == 128 + signum
