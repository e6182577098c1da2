"""Every output is a regular file or absent, checked before any work, and written whole.

Real devices, FIFOs, directories, a path under a regular file, a read-only mount and a
full disk (a small tmpfs): the tool refuses or fails with one line, exit 2, and leaves
neither a partial file nor a changed target behind.
"""

from __future__ import annotations

import contextlib
import os
import stat
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from segway_mj.cli import main
from segway_mj.outputs import atomic_output, check_output, partial_path
from segway_mj.scenario import ScenarioError

DEV_FULL = Path("/dev/full")


@pytest.fixture(autouse=True)
def _isolated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)


def cli(*argv: str | Path) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as exc:
        assert isinstance(exc.code, int), exc.code
        return exc.code


def one_error_line(capsys: pytest.CaptureFixture[str], *mentions: str) -> str:
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("segway-mj: error: "), lines[0]
    for text in mentions:
        assert text in lines[0], (text, lines[0])
    return lines[0]


@contextlib.contextmanager
def tmpfs(where: Path, *options: str) -> Iterator[Path]:
    """A real small (or read-only) filesystem at ``where``; skips where mounting is denied."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    where.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", ",".join(options), "tmpfs", str(where)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=True)


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "pipe.out"
    os.mkfifo(path)
    return path


@pytest.fixture
def broken_log(tmp_path: Path) -> Path:
    """A real MCAP log cut short, as a killed writer leaves it."""
    from segway_mj import scenario
    from segway_mj.logs.mcap.sink import McapSink
    from segway_mj.sim import simulate

    whole = tmp_path / "whole.mcap"
    simulate(scenario.load("paper-fig2", ["duration_s=3"]), sinks=[McapSink(whole)])
    cut = tmp_path / "cut.mcap"
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    return cut


# ---------------------------------------------------------------- check_output


@pytest.mark.parametrize("kind", ["device", "fifo", "directory"])
def test_a_non_regular_target_is_refused_and_left_alone(
    kind: str, tmp_path: Path, fifo: Path
) -> None:
    target = {"device": DEV_FULL, "fifo": fifo, "directory": tmp_path}[kind]
    before = os.stat(target)
    with pytest.raises(ScenarioError) as err:
        check_output(target, "-o")
    assert str(err.value).startswith(f"-o: {target}: is a "), err.value
    assert {"device": "a device", "fifo": "a FIFO", "directory": "a directory"}[kind] in str(
        err.value
    )
    after = os.stat(target)
    assert (after.st_mode, after.st_ino, after.st_rdev) == (
        before.st_mode,
        before.st_ino,
        before.st_rdev,
    )


def test_a_path_under_a_regular_file_says_not_a_directory(tmp_path: Path) -> None:
    plain = tmp_path / "plain.txt"
    plain.write_text("x", encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        check_output(plain / "sub" / "out.mcap", "--mcap")
    assert f"{plain} is not a directory" in str(err.value)
    assert "File exists" not in str(err.value)


def test_check_creates_nothing(tmp_path: Path) -> None:
    check_output(tmp_path / "a" / "b" / "out.parquet", "-o")
    check_output(tmp_path / "figs", "--out", folder=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cwd"]


def test_a_regular_file_and_an_absent_one_are_fine(tmp_path: Path) -> None:
    existing = tmp_path / "old.md"
    existing.write_text("old", encoding="utf-8")
    check_output(existing, "--report")
    check_output(tmp_path / "new.md", "--report")


def test_atomic_output_replaces_only_when_complete(tmp_path: Path) -> None:
    target = tmp_path / "report.md"
    target.write_text("old", encoding="utf-8")
    with pytest.raises(KeyboardInterrupt), atomic_output(target) as tmp:
        tmp.write_text("half", encoding="utf-8")
        raise KeyboardInterrupt  # what Ctrl-C raises in the middle of a write
    assert target.read_text(encoding="utf-8") == "old"
    assert not partial_path(target).exists()
    with atomic_output(target) as tmp:
        tmp.write_text("new", encoding="utf-8")
    assert target.read_text(encoding="utf-8") == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cwd", "report.md"]


# ---------------------------------------------------------------- the commands


def test_recover_refuses_a_device_and_keeps_it(
    broken_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli("recover", broken_log, "-o", DEV_FULL) == 2
    one_error_line(capsys, "-o", "/dev/full", "a device")
    assert stat.S_ISCHR(os.stat(DEV_FULL).st_mode)


@pytest.mark.parametrize("kind", ["fifo", "directory"])
def test_recover_refuses_a_fifo_or_a_directory(
    kind: str, broken_log: Path, fifo: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = fifo if kind == "fifo" else tmp_path / "cwd"
    assert cli("recover", broken_log, "-o", target) == 2
    one_error_line(capsys, "-o", str(target))
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_recover_replaces_an_existing_regular_file(
    broken_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from segway_mj.logs.mcap.read import read_log

    target = tmp_path / "fixed.mcap"
    target.write_bytes(b"an older file")
    assert cli("recover", broken_log, "-o", target) == 0
    cols, meta = read_log(target)
    assert len(cols["t"]) > 0 and meta["recovered"]["complete"] == "false"
    assert not partial_path(target).exists()


def test_recover_onto_a_full_disk_leaves_nothing(
    broken_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with tmpfs(tmp_path / "full", "size=64k") as disk:
        (disk / "filler").write_bytes(b"\0" * 40_000)
        target = disk / "fixed.mcap"
        assert cli("recover", broken_log, "-o", target) == 2
        line = one_error_line(capsys, str(target), "No space left on device")
        assert ".partial" not in line  # the error names the output, not a file never made
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]


@pytest.mark.parametrize("kind", ["device", "fifo", "directory", "under-a-file"])
def test_run_refuses_a_bad_mcap_path_before_any_work(
    kind: str, fifo: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plain = tmp_path / "plain"
    plain.write_bytes(b"")
    target = {
        "device": DEV_FULL,
        "fifo": fifo,
        "directory": tmp_path,
        "under-a-file": plain / "x.mcap",
    }[kind]
    start = time.monotonic()
    assert cli("run", "paper-fig2", "--mcap", target) == 2
    assert time.monotonic() - start < 5.0  # refused before the 20 s run
    one_error_line(capsys, "--mcap", str(target))
    assert capsys.readouterr().out == ""
    assert not partial_path(target).exists()


def test_run_on_a_read_only_mount(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with tmpfs(tmp_path / "ro", "ro", "size=64k") as ro:
        assert cli("run", "paper-fig2", "--out", ro / "runs") == 2
        one_error_line(capsys, "--out", "Read-only file system")
        assert cli("recover", tmp_path / "nothing.mcap", "-o", ro / "x.mcap") == 2
        one_error_line(capsys, "-o", "Read-only file system")


def test_run_onto_a_full_disk_leaves_no_partial(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with tmpfs(tmp_path / "full", "size=64k") as disk:
        target = disk / "fig2.mcap"
        assert cli("run", "paper-fig2", "--set", "duration_s=5", "--mcap", target) == 2
        one_error_line(capsys, str(target), "No space left on device")
        assert list(disk.iterdir()) == []


@pytest.mark.parametrize("flag", ["--report", "--out"])
def test_figures_refuse_bad_targets_before_any_work(
    flag: str, fifo: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    if flag == "--report":
        argv = ["figures", "--out", tmp_path / "figs", "--report", fifo]
        bad = str(fifo)
    else:
        figs = tmp_path / "figs"
        (figs / "fig4.png").mkdir(parents=True)  # a directory where a PNG goes
        argv = ["figures", "--out", figs]
        bad = str(figs / "fig4.png")
    start = time.monotonic()
    assert cli(*argv, "--fast") == 2
    assert time.monotonic() - start < 5.0
    one_error_line(capsys, flag, bad)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


@pytest.mark.parametrize("flag", ["-o", "--plot"])
def test_sweep_refuses_a_device(flag: str, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("pyarrow")
    pytest.importorskip("matplotlib")
    assert cli("sweep", "tilt-zeta0", flag, DEV_FULL) == 2
    one_error_line(capsys, flag, "/dev/full", "a device")
    assert stat.S_ISCHR(os.stat(DEV_FULL).st_mode)


def test_sweep_results_onto_a_full_disk_leave_no_partial(tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    from segway_mj.studies import sweep as sweep_mod

    spec = sweep_mod.load("tilt-zeta0")
    with tmpfs(tmp_path / "full", "size=64k") as disk:
        (disk / "filler").write_bytes(b"\0" * 60_000)
        target = disk / "r.parquet"
        rows = [{"run_id": f"{i:064x}", "x": float(i)} for i in range(2000)]
        with pytest.raises(OSError) as err:
            sweep_mod.write_results(target, spec, rows, complete=False)
        assert err.value.filename == str(target)
        assert "No space left on device" in str(err.value), err.value
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]
