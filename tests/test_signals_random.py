"""Real stop signals at seeded random moments to real ``run``, ``check``, ``figures --fast``
and ``sweep`` processes (a process pool, and ``--workers 1``).

Each command runs once undisturbed (the reference), then once per signal: SIGINT to its
process group (what Ctrl-C in a terminal does), SIGTERM and SIGHUP to the process or its
group. The moment is drawn, seeded, over the reference's working time (from the moment the
command catches SIGTERM, and for a process pool has its workers, to its exit): early, in
the middle or late. Whatever the moment: exit 128 + the signal (or the reference's code if
the work was done first), no
traceback, one line saying it was interrupted, every output valid, no partial file, and a
sweep run again resumes to exactly the reference's rows.
"""

from __future__ import annotations

import math
import os
import random
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from reliability import (
    FINISH_S,
    catches,
    check_outputs,
    cli_process,
    error_lines,
    kill_quietly,
    partials,
    tally,
    wait_for,
)

SWEEP = """name = "tiny"
base = "paper-fig2"
set = ["duration_s=40"]
chunk = 1

[grid]
"plant.m" = [40.0, 80.0, 120.0]
"initial.theta_deg" = [5.0, 20.0]
"""

COMMANDS = {
    "run": ["run", "paper-fig2", "--set", "duration_s=60", "--mcap", "out/run.mcap"],
    "check": ["check"],
    "figures": ["figures", "--fast", "--out", "out/fig", "--report", "out/report.md"],
    "sweep": ["sweep", "tiny.toml", "-o", "out/tiny.parquet"],
    "sweep-1": ["sweep", "tiny.toml", "-o", "out/tiny.parquet", "--workers", "1"],
}
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@dataclass
class Outcome:
    code: int
    stdout: str
    stderr: str
    ready: float  # s from the start until the command caught SIGTERM
    span: float  # s from then until it exited
    sent_at: float | None = None


def start(work: Path, argv: list[str]) -> Any:
    """The command in a session of its own, SIGINT, SIGTERM and SIGHUP at their defaults
    (``cli_process``) whatever the shell running pytest ignores."""
    work.mkdir(parents=True, exist_ok=True)
    (work / "tiny.toml").write_text(SWEEP)
    return cli_process(*argv, cwd=work, start_new_session=True)


def wait_ready(proc: Any, t0: float) -> float:
    """Until the command has its stop-signal handlers (before that a signal is the
    interpreter's default: see the test of that window below). On a loaded machine the
    start may take minutes."""
    wait_for(
        lambda: catches(proc.pid, signal.SIGTERM), "the command never started", proc, poll=0.002
    )
    return time.monotonic() - t0


def execute(
    work: Path, argv: list[str], sig: int | None = None, at: float = 0.0, group: bool = False
) -> Outcome:
    t0 = time.monotonic()
    proc = start(work, argv)
    try:
        ready = wait_ready(proc, t0)
        sent = None
        if sig is not None:
            deadline = t0 + ready + at
            while time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.002)
            if proc.poll() is None:
                (os.killpg if group else os.kill)(proc.pid, sig)
                sent = time.monotonic() - t0 - ready
                tally("signals sent")
        out, err = proc.communicate(timeout=FINISH_S)
    finally:
        kill_quietly(proc)
    return Outcome(proc.returncode, out, err, ready, time.monotonic() - t0 - ready, sent)


def outputs(work: Path) -> list[Path]:
    out = work / "out"
    return sorted(p for p in out.rglob("*") if p.is_file()) if out.exists() else []


def rows_of(path: Path) -> list[dict[str, Any]]:
    from segway_mj.studies.sweep import read_results

    rows, meta = read_results(path)
    assert meta["segway_mj.complete"] == "true"
    return sorted(rows, key=lambda r: r["run_id"])


def same_rows(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k, va in ra.items():
            vb = rb[k]
            if isinstance(va, float) and math.isnan(va):
                assert isinstance(vb, float) and math.isnan(vb), k
            else:
                assert va == vb, (k, va, vb)


_REFERENCES: dict[str, Outcome] = {}


def reference(name: str, root: Path) -> Outcome:
    if name not in _REFERENCES:
        work = root / f"reference-{name}"
        ref = execute(work, COMMANDS[name])
        assert ref.code in (0, 1), ref.stderr
        assert check_outputs(outputs(work)) == []
        if name.startswith("sweep"):
            ref.stdout = str(work / "out" / "tiny.parquet")  # where its rows are
        _REFERENCES[name] = ref
    return _REFERENCES[name]


@pytest.fixture(scope="module")
def refs_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("references")


CASES = [
    pytest.param(
        name,
        sig,
        id=f"{name}-{signal.Signals(sig).name}",
    )
    for name in COMMANDS
    for sig in SIGNALS
]


@pytest.mark.parametrize(("name", "sig"), CASES)
def test_a_stop_signal_at_a_random_moment(
    name: str, sig: int, tmp_path: Path, refs_root: Path
) -> None:
    ref = reference(name, refs_root)
    # Seeded: the same moments every time. Each command gets an early, a middle and a
    # late signal (which signal comes when rotates from command to command).
    rng = random.Random(f"{name}-{int(sig)}")
    third = (list(COMMANDS).index(name) + SIGNALS.index(sig)) % 3
    at = rng.uniform(0.3 * third, 0.3 * (third + 1)) * ref.span
    group = sig == signal.SIGINT or rng.random() < 0.5
    work = tmp_path / "work"
    got = execute(work, COMMANDS[name], sig, at, group)
    signame = signal.Signals(sig).name
    why = f"{signame} at {at:.3f} s of {ref.span:.3f} s: {got.code}\n{got.stderr}"

    assert "Traceback" not in got.stderr, why
    assert partials(work) == [], why
    problems = check_outputs(outputs(work))
    assert problems == [], (problems, why)
    lines = error_lines(got.stderr)
    if got.code == 128 + sig:
        assert len(lines) == 1 and lines[0].startswith(f"segway-mj: interrupted ({signame})"), why
    else:  # the signal came after the work was done
        assert got.sent_at is None or got.sent_at > 0.5 * ref.span, why
        # Its work was done; a signal after main() returned meets the default action.
        assert got.code in (ref.code, -sig) and lines == [], why
    if name == "run" and got.code == 128 + sig and (work / "out" / "run.mcap").exists():
        from segway_mj.logs.mcap.read import read_log

        cols, meta = read_log(work / "out" / "run.mcap")
        # The run may have finished just before the signal (which then cut the summary):
        # its log is then whole.
        status = meta["run"]["status"]
        assert status == "interrupted" or (status == "completed" and len(cols["t"]) == 60_000), (
            status,
            why,
        )
    if name.startswith("sweep"):
        again = execute(work, COMMANDS[name])  # the same command resumes
        assert again.code == 0, again.stderr
        same_rows(rows_of(work / "out" / "tiny.parquet"), rows_of(Path(ref.stdout)))


def stopped(pid: int) -> bool:
    """Whether ``pid`` is stopped (state T in /proc/PID/stat)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "T"
    except OSError:
        return False


def test_a_signal_before_the_handlers_is_the_default_and_leaves_nothing(
    tmp_path: Path,
) -> None:
    """SIGTERM while Python is still importing: killed by the default action, nothing
    written (the work had not begun)."""
    work = tmp_path / "work"
    proc = start(work, COMMANDS["run"])  # returns once the child has exec'd Python
    try:
        # Held still at once, however fast or slow the machine: checked to have no handler
        # yet, the SIGTERM is the default action's (fatal even to a stopped process).
        os.kill(proc.pid, signal.SIGSTOP)
        wait_for(lambda: stopped(proc.pid), "the command never stopped", proc, timeout=60)
        assert not catches(proc.pid, signal.SIGTERM), "its handlers came before the SIGSTOP"
        os.kill(proc.pid, signal.SIGTERM)
        tally("signals sent")
        os.kill(proc.pid, signal.SIGCONT)
        _, err = proc.communicate(timeout=FINISH_S)
    finally:
        kill_quietly(proc)
    assert proc.returncode == -signal.SIGTERM, err
    assert "Traceback" not in err
    assert check_outputs(outputs(work)) == [] and partials(work) == []
