"""Faults injected into real runs: a state that blows up, a disk that fills mid-run, an
output folder made read-only mid-run, a Dask worker killed mid-sweep.

Each must end with a named verdict or one error line, and lose nothing finished: a log is
whole or absent, the results of the chunks done before the fault are kept and resume to
the rows of an undisturbed sweep.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from reliability import (
    CLI,
    ENV,
    assert_clean_stderr,
    check_outputs,
    cli_in_process,
    cli_process,
    free_port,
    kill_quietly,
    partials,
    popen,
    remount,
    tally,
    tmpfs,
)

from segway_mj.logs.mcap.read import read_log

# A feather of a Segway (every mass and inertia at its smallest) given a 1 kN·m pitch pulse:
# an acceleration of 1e9 rad/s² in the first step of the pulse, on every MuJoCo release.
BLOW_UP = """name = "blow-up"
duration_s = 3.0

[plant]
m = 1e-3
M = 1e-3
l = 1e-3
Ib = 1e-6
Iw = 1e-6

[[disturbance]]
kind = "pitch_torque"
start_s = 1.0
end_s = 1.5
torque_nm = 1e3
"""

SWEEP = """name = "faults"
base = "paper-fig2"
set = ["duration_s=40"]
chunk = 1

[grid]
"plant.m" = [40.0, 80.0, 120.0, 160.0]
"initial.theta_deg" = [5.0, 20.0]
"""


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    (tmp_path / "blow-up.toml").write_text(BLOW_UP)
    (tmp_path / "faults.toml").write_text(SWEEP)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def rows(path: Path) -> list[dict[str, Any]]:
    from segway_mj.studies.sweep import read_results

    got, _ = read_results(path)
    return sorted(got, key=lambda r: r["run_id"])


def same_rows(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    assert [r["run_id"] for r in a] == [r["run_id"] for r in b]
    for ra, rb in zip(a, b, strict=True):
        for k, va in ra.items():
            vb = rb[k]
            assert (va == vb) or (isinstance(va, float) and math.isnan(va) and math.isnan(vb)), k


@pytest.fixture(scope="module")
def reference_rows(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    """The undisturbed sweep's rows (sequential, in this process)."""
    folder = tmp_path_factory.mktemp("reference")
    (folder / "faults.toml").write_text(SWEEP)
    out = folder / "ref.parquet"
    assert (
        cli_in_process(["sweep", str(folder / "faults.toml"), "-o", str(out), "--workers", "1"])
        == 0
    )
    return rows(out)


# ---------------------------------------------------------------- a state that blows up


def test_a_blow_up_ends_the_run_at_its_step_with_a_named_verdict(
    work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tally("faults injected")
    code = cli_in_process(["run", "blow-up.toml", "--mcap", "b.mcap"])
    out, err = capsys.readouterr()
    assert code == 1 and err == ""
    assert "status            simulation_unstable at t = 1.001 s" in out
    assert "an acceleration reached 9.99e+08 (bound 1e+08)" in out
    assert not (work / "MUJOCO_LOG.TXT").exists()  # MuJoCo's own log file stays off
    cols, meta = read_log(work / "b.mcap")
    assert meta["run"]["status"] == "diverged"
    assert "simulation_unstable" in meta["run"]["events"]
    # No row of the reset state is logged as physics: the log stops before the pulse.
    assert cols["t"][-1] < 1.0 + 1e-9 and np.isfinite(cols["theta"]).all()
    assert check_outputs([work / "b.mcap"]) == []


def test_after_a_blow_up_the_final_state_is_the_last_physical_row(work: Path) -> None:
    from segway_mj import scenario
    from segway_mj.logs.mcap.sink import McapSink
    from segway_mj.sim import simulate

    tally("faults injected")
    run = simulate(scenario.load("blow-up.toml"), sinks=[McapSink(work / "b.mcap")])
    cols, _ = read_log(work / "b.mcap")
    assert run.stats.final_theta == cols["theta"][-1]
    assert run.stats.final_x == cols["x"][-1]


def test_a_blow_up_in_check_and_in_a_sweep_is_a_named_row(
    work: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tally("faults injected", 2)
    assert cli_in_process(["check", "blow-up.toml", "paper-fig2"]) == 1
    out, err = capsys.readouterr()
    assert err == ""
    assert "simulation_unstable at t = 1.001 s" in out and "1 passed, 1 failed" in out
    (work / "bs.toml").write_text(
        'name = "bs"\nbase = "blow-up.toml"\n[grid]\n"disturbance.0.torque_nm" = [1e3, 1e-6]\n'
    )
    code = cli_in_process(["sweep", "bs.toml", "-o", "bs.parquet"])  # the process pool
    _, err = capsys.readouterr()
    assert code == 0, err
    got = {r["disturbance.0.torque_nm"]: r for r in rows(work / "bs.parquet")}
    assert got[1e3]["diverged"] and got[1e3]["reason"] == "simulation_unstable"
    assert not got[1e-6]["diverged"]
    assert not (work / "MUJOCO_LOG.TXT").exists()


# ---------------------------------------------------------------- a disk that fills


def test_a_disk_that_fills_mid_run_is_one_line_and_no_half_log(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "small", "512k") as small:
        tally("faults injected")
        proc = cli_process(
            "run", "paper-fig2", "--set", "duration_s=60", "--mcap", small / "run.mcap"
        )
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (out, err)
        assert_clean_stderr(2, err)
        assert "No space left on device" in err and "run.mcap" in err
        assert list(small.iterdir()) == []  # neither a half log nor a partial


def first_part(out: Path) -> list[Path]:
    """The finished chunks a running sweep has written beside its results file."""
    from segway_mj.studies.sweep import parts_dir

    folder = parts_dir(out)
    return sorted(folder.glob("*.parquet")) if folder.is_dir() else []


def stored(out: Path) -> int:
    """Rows kept of a stopped sweep: in its results file and in the parts not merged yet
    (the next run merges them)."""
    from segway_mj.studies.sweep import stored_tables

    return sum(t.num_rows for t in stored_tables(out))


def test_a_disk_that_fills_mid_sweep_keeps_the_chunks_done(
    tmp_path: Path, reference_rows: list[dict[str, Any]]
) -> None:
    (tmp_path / "faults.toml").write_text(SWEEP)
    with tmpfs(tmp_path / "small", "4m") as small:
        tally("faults injected")
        out = small / "faults.parquet"
        argv = ["sweep", "faults.toml", "-o", str(out), "--workers", "1"]
        proc = cli_process(*argv, cwd=tmp_path)
        try:
            deadline = time.monotonic() + 120
            while not first_part(out):  # the first chunk is written: fill the disk up
                assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
                time.sleep(0.005)
            # Leave less room than the next part needs.
            st = os.statvfs(small)
            room = st.f_bavail * st.f_frsize - first_part(out)[0].stat().st_size // 2
            with open(small / "filler", "wb") as f:
                f.write(b"\0" * max(0, room))
            _, err = proc.communicate(timeout=300)
        finally:
            kill_quietly(proc)
        (small / "filler").unlink()
        assert proc.returncode == 2, err
        assert_clean_stderr(2, err)
        assert "No space left on device" in err
        assert partials(small) == []
        kept = stored(out)  # what was written before the disk filled is whole
        assert 0 < kept < len(reference_rows), kept
        # Space again: the same command resumes.
        proc = cli_process(*argv, cwd=tmp_path)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        same_rows(rows(out), reference_rows)


# ---------------------------------------------------------------- a folder made read-only


def test_a_folder_made_read_only_mid_sweep_keeps_the_chunks_done(
    tmp_path: Path, reference_rows: list[dict[str, Any]]
) -> None:
    (tmp_path / "faults.toml").write_text(SWEEP)
    with tmpfs(tmp_path / "outs", "8m") as outs:
        tally("faults injected")
        out = outs / "faults.parquet"
        argv = ["sweep", "faults.toml", "-o", str(out), "--workers", "1"]
        proc = cli_process(*argv, cwd=tmp_path)
        try:
            deadline = time.monotonic() + 120
            while not first_part(out):  # the first chunk is written: make the folder read-only
                assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
                time.sleep(0.005)
            while remount(outs, "ro").returncode != 0:  # busy only while a write is open
                assert proc.poll() is None, proc.communicate()
            _, err = proc.communicate(timeout=300)
        finally:
            kill_quietly(proc)
        assert proc.returncode == 2, err
        assert_clean_stderr(2, err)
        assert "Read-only file system" in err and "faults.parquet" in err
        kept = stored(out)  # in the results file or still in its parts: whole either way
        assert 0 < kept < len(reference_rows)
        assert remount(outs, "rw").returncode == 0
        assert partials(outs) == []
        proc = cli_process(*argv, cwd=tmp_path)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        same_rows(rows(out), reference_rows)


def test_a_log_being_written_keeps_its_folder_writable(tmp_path: Path) -> None:
    """``mount -o remount,ro`` of the folder of a run's open log is refused by the kernel
    (busy) for as long as the log is written; the run and its log finish. Once the log is
    closed the remount succeeds, and nothing half written is there."""
    with tmpfs(tmp_path / "outs", "64m") as outs:
        tally("faults injected")
        log = outs / "run.mcap"
        proc = cli_process("run", "paper-fig2", "--set", "duration_s=30", "--mcap", log)
        refused = 0
        try:
            while proc.poll() is None:
                if log.exists():
                    got = remount(outs, "ro")
                    if got.returncode == 0:
                        break
                    refused += "busy" in got.stderr
                time.sleep(0.01)
            _, err = proc.communicate(timeout=120)
        finally:
            kill_quietly(proc)
            remount(outs, "rw")
        assert refused > 0  # it was tried while the log was open
        assert proc.returncode in (0, 1), err
        assert_clean_stderr(proc.returncode, err)
        cols, meta = read_log(log)
        assert meta["run"]["status"] == "completed" and len(cols["t"]) == 30_000
        assert partials(outs) == []


# ---------------------------------------------------------------- a Dask worker killed


def _wait_for(predicate: Any, what: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real Dask scheduler with one worker, both on 127.0.0.1, as separate processes."""
    pytest.importorskip("distributed")
    folder = tmp_path_factory.mktemp("dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [str(Path(CLI[0]).parent / "dask")]
    if not Path(dask[0]).exists():
        dask = [CLI[0], "-m", "distributed.cli.dask_scheduler"]
    procs = [
        popen(
            [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            cwd=folder,
            env=ENV,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        procs.append(start_worker(address, folder))
        _wait_for(lambda: len(workers(address)) == 1, "the worker never joined")
        yield address
    finally:
        for p in reversed(procs):
            kill_quietly(p, signal.SIGTERM)


def start_worker(address: str, folder: Path) -> subprocess.Popen[bytes]:
    dask = Path(CLI[0]).parent / "dask"
    return popen(
        [
            str(dask),
            "worker",
            address,
            "--nthreads",
            "1",
            "--no-nanny",
            "--no-dashboard",
            "--host",
            "127.0.0.1",
        ],
        cwd=folder,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def workers(address: str) -> dict[str, Any]:
    from dask.distributed import Client

    with Client(address, timeout="60s") as client:  # a loaded machine: the scheduler is slow
        return dict(client.scheduler_info()["workers"])


def processing(address: str) -> dict[str, Any]:
    from dask.distributed import Client

    with Client(address, timeout="60s") as client:  # a loaded machine: the scheduler is slow
        return dict(client.processing())


def test_a_sweep_on_the_cluster_gives_the_local_rows(
    tmp_path: Path, scheduler: str, reference_rows: list[dict[str, Any]]
) -> None:
    (tmp_path / "faults.toml").write_text(SWEEP)
    out = tmp_path / "cluster.parquet"
    proc = cli_process("sweep", "faults.toml", "-o", out, "--cluster", scheduler, cwd=tmp_path)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    same_rows(rows(out), reference_rows)


def test_a_dask_worker_killed_mid_sweep(
    tmp_path: Path, scheduler: str, reference_rows: list[dict[str, Any]]
) -> None:
    """SIGKILL a worker while it runs a chunk: the scheduler gives its work to the other
    worker, the sweep completes with every row, and the rows are the local ones."""
    (tmp_path / "faults.toml").write_text(SWEEP)
    before = set(workers(scheduler))
    victim = start_worker(scheduler, tmp_path)
    try:
        _wait_for(lambda: len(workers(scheduler)) == len(before) + 1, "the worker never joined")
        (name,) = set(workers(scheduler)) - before
        out = tmp_path / "killed.parquet"
        proc = cli_process("sweep", "faults.toml", "-o", out, "--cluster", scheduler, cwd=tmp_path)
        try:
            _wait_for(lambda: processing(scheduler).get(name), "the worker never got a chunk")
            victim.kill()
            tally("faults injected")
            _, err = proc.communicate(timeout=300)
        finally:
            kill_quietly(proc)
    finally:
        kill_quietly(victim)
    assert proc.returncode == 0, err
    assert_clean_stderr(0, err)
    same_rows(rows(out), reference_rows)
    assert partials(tmp_path) == []
    assert not os.path.exists(tmp_path / "MUJOCO_LOG.TXT")
