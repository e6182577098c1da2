"""The league's results file and its entrants: a league on a file keeps the rows of earlier
leagues, a file it cannot merge into is refused before any run, one study at a time holds a
results file, every entrant is checked before a worker starts, and labels name them."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from reliability import CLI, ENV, FINISH_S, assert_clean_stderr, cli_process, kill_quietly, wait_for

from segway_mj.cli import main
from segway_mj.scenario import ScenarioError
from segway_mj.studies import league, results

SHORT = """description = "one short run"
[[run]]
scenario = "paper-fig6a"
set = ["duration_s=1.0"]
"""

LAW = '''
class PD:
    """A plain PD on the tilt, with its gains as constructor arguments."""

    def __init__(self, kp=300.0, kd=40.0):
        self.kp, self.kd = kp, kd

    def reset(self, *, control_period):
        pass

    def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):
        return self.kp * theta + self.kd * theta_dot
'''


@pytest.fixture
def place(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A current folder with a one-run suite, a user's law and two overlays of it."""
    (tmp_path / "short.toml").write_text(SHORT, encoding="utf-8")
    (tmp_path / "my_law.py").write_text(LAW, encoding="utf-8")
    (tmp_path / "soft.toml").write_text(
        'label = "soft-pd"\n[controller]\ntype = "my_law.py:PD"\n[controller.custom]\nkp = 200.0\n',
        encoding="utf-8",
    )
    (tmp_path / "stiff.toml").write_text(
        '[controller]\ntype = "my_law.py:PD"\n[controller.custom]\nkp = 500.0\n', encoding="utf-8"
    )
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _league(*args: str) -> int:
    return main(["league", "--suite", "short.toml", "--workers", "1", *args])


def _rows(path: Path) -> list[dict]:
    return pq.read_table(path).to_pylist()


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]) for k in a)


def test_a_league_on_a_file_keeps_the_rows_of_earlier_leagues(place: Path, capsys) -> None:
    out = place / "L.parquet"
    assert _league("--controllers", "ppc,lqr,pid", "-o", str(out)) == 0
    first = _rows(out)
    assert [r["controller"] for r in first] == ["ppc", "lqr", "pid"]
    # A smaller league on the same file: its run is there already, nothing is dropped.
    assert _league("--controllers", "pid", "-o", str(out)) == 0
    assert "(1 of 1 runs)" in capsys.readouterr().out
    assert [r["controller"] for r in _rows(out)] == ["ppc", "lqr", "pid"]
    # New entrants are added after the rows the file held, which are kept as they were.
    assert _league("--controllers", "pid,fast=pid,soft.toml", "-o", str(out)) == 0
    after = _rows(out)
    assert [r["controller"] for r in after] == ["ppc", "lqr", "pid", "fast", "soft-pd"]
    assert all(_same(a, b) for a, b in zip(first, after, strict=False))
    printed = capsys.readouterr().out
    assert "| ppc |" not in printed and "| soft-pd |" in printed  # this league's table only
    assert pq.read_table(out).schema.metadata[b"segway_mj.complete"] == b"true"


def _sweep_file(path: Path) -> None:
    table = pa.table({"run_id": ["a"], "settle_time": [1.0]})
    meta = {b"segway_mj.studies.sweep": b'name = "s"\n', b"segway_mj.complete": b"true"}
    pq.write_table(table.replace_schema_metadata(meta), path)


def _other_suite_league(path: Path) -> None:
    table = pa.table({"run_id": ["a"], "controller": ["pid"], "scenario": ["x"]})
    pq.write_table(table.replace_schema_metadata({b"segway_mj.league_suite": b"paper"}), path)


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (_sweep_file, "holds a sweep's results, not a league's"),
        (lambda p: p.write_text("not parquet"), "file: not a league results file"),
        (lambda p: pq.write_table(pa.table({"x": [1]}), p), "not a league results file (no league"),
        (_other_suite_league, "holds the league of suite 'paper', not 'short'"),
    ],
    ids=["sweep", "text", "plain-parquet", "other-suite"],
)
def test_a_file_the_league_cannot_merge_into_is_refused_before_any_run(
    place: Path, capsys, monkeypatch, make, needle
) -> None:
    out = place / "R.parquet"
    make(out)
    before = out.read_bytes()
    monkeypatch.setattr(league, "run_job", lambda job: pytest.fail("a run started"))
    assert _league("--controllers", "pid", "-o", str(out)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and str(out) in err, err
    assert out.read_bytes() == before
    assert not results.parts_dir(out).exists() and not results.lock_path(out).exists()


def test_entrants_carry_labels_and_a_class_may_enter_twice(place: Path) -> None:
    got = league.parse_entrants("pid,slow=pid,my_law.py:PD,soft.toml,stiff.toml,hard=stiff.toml")
    assert [e.label for e in got] == ["pid", "slow", "PD", "soft-pd", "stiff", "hard"]
    assert got[1].controller == "pid" and got[2].controller == "my_law.py:PD"
    assert "controller.custom.kp=200.0" in got[3].overrides
    assert not any(a.startswith("label=") for a in got[3].overrides)
    jobs = league.jobs(league.load_suite("short.toml"), got)
    assert len({league.scenario_id(j) for j in jobs}) == 4  # pid twice: one run, two labels
    with pytest.raises(ScenarioError, match=r"a controller is listed twice \(label 'PD'"):
        league.parse_entrants("my_law.py:PD,other.mod:PD")
    with pytest.raises(ScenarioError, match="a label is letters"):
        league.parse_entrants("my label=pid")


@pytest.mark.parametrize(
    ("entrant", "needle"),
    [
        ("nowhere_mod:Law", "cannot import 'nowhere_mod'"),
        ("my_law.py:Nope", "has no class 'Nope'"),
        ("bad.toml", "[controller.custom]"),
    ],
)
def test_a_bad_outside_entrant_is_one_line_before_any_worker_starts(
    place: Path, entrant: str, needle: str
) -> None:
    (place / "bad.toml").write_text(
        '[controller]\ntype = "my_law.py:PD"\n[controller.custom]\nkgain = 1.0\n', encoding="utf-8"
    )
    out = place / "out.parquet"
    proc = subprocess.run(
        [*CLI, "league", "--suite", "short.toml", "--controllers", f"pid,{entrant},lqr",
         "--workers", "2", "-o", str(out)],
        cwd=place, env=ENV, capture_output=True, text=True, timeout=FINISH_S,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert_clean_stderr(proc.returncode, proc.stderr)
    assert needle in proc.stderr
    assert not out.exists() and not results.parts_dir(out).exists()


@pytest.mark.parametrize("suffix", [".xyz", ""])
def test_a_league_plot_whose_suffix_names_no_format_is_refused_first(
    place: Path, capsys, monkeypatch, suffix: str
) -> None:
    monkeypatch.setattr(league, "run_job", lambda job: pytest.fail("a run started"))
    out = place / "L.parquet"
    for flag in ("--plot", "--roa"):
        assert _league("--controllers", "pid", "-o", str(out), flag, f"fig{suffix}") == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{flag}: fig{suffix}: the suffix names" in err, err
    assert not out.exists()


def test_a_league_plot_is_written_in_the_format_its_suffix_names(place: Path) -> None:
    assert _league("--controllers", "pid", "-o", "L.parquet", "--plot", "l.svg") == 0
    assert (place / "l.svg").read_text(encoding="utf-8").lstrip().startswith("<?xml")
    assert _league("--controllers", "pid", "-o", "L.parquet", "--plot", "l.pdf") == 0
    assert (place / "l.pdf").read_bytes().startswith(b"%PDF")


def test_a_second_study_on_a_results_file_in_use_is_refused(place: Path) -> None:
    (place / "long.toml").write_text(
        '[[run]]\nscenario = "paper-fig6a"\nset = ["duration_s=60.0"]\n', encoding="utf-8"
    )
    (place / "tiny.toml").write_text(
        'name = "tiny"\nbase = "paper-fig2"\nset = ["duration_s=1"]\n[grid]\n"plant.m" = [60.0]\n',
        encoding="utf-8",
    )
    out = place / "busy.parquet"
    lock = results.lock_path(out)
    first = cli_process(
        "league", "--suite", "long.toml", "--controllers", "mpc", "--workers", "1", "-o", out,
        cwd=place,
    )  # fmt: skip
    try:
        wait_for(
            lambda: lock.exists() and lock.read_text().strip() == str(first.pid),
            "the first league never held its results file",
            first,
        )
        for argv in (
            ["league", "--suite", "short.toml", "--controllers", "pid", "-o", str(out)],
            ["sweep", "tiny.toml", "-o", str(out), "--workers", "1"],
        ):
            second = subprocess.run(
                [*CLI, *argv], cwd=place, env=ENV, capture_output=True, text=True,
                timeout=FINISH_S,
            )  # fmt: skip
            assert second.returncode == 2, second.stderr
            assert_clean_stderr(second.returncode, second.stderr)
            assert f"in use by another run (pid {first.pid})" in second.stderr
        assert first.poll() is None  # the first one goes on, untouched
        first.send_signal(signal.SIGTERM)
        _, err = first.communicate(timeout=FINISH_S)
    finally:
        kill_quietly(first)
    assert first.returncode == 128 + signal.SIGTERM, err
    assert not lock.exists()
    # Free again: the next one runs.
    assert _league("--controllers", "pid", "-o", str(out)) == 0


@pytest.mark.parametrize(
    ("flag", "target", "needle"),
    [
        ("--markdown", "/proc/version", "cannot write there: /proc takes no new files"),
        ("--markdown", "/dev/null", "is a device, not a regular file"),
        ("--markdown", "adir", "is a directory, not a regular file"),
        ("--markdown", "fifo", "is a FIFO, not a regular file"),
        ("--markdown", "L.parquet", "is also the -o output"),
        ("--plot", "L.parquet", "is also the -o output"),
        ("-o", "afile/L.parquet", "afile is not a directory"),
    ],
)
def test_a_league_output_that_cannot_be_written_is_one_line_before_any_run(
    place: Path, capsys, monkeypatch, flag: str, target: str, needle: str
) -> None:
    import os

    (place / "adir").mkdir()
    os.mkfifo(place / "fifo")
    (place / "afile").write_text("a file")
    monkeypatch.setattr(league, "run_job", lambda job: pytest.fail("a run started"))
    args = ["-o", "L.parquet"] if flag != "-o" else []
    assert _league("--controllers", "pid", *args, flag, target) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{flag}: {target}" in err and needle in err, err
    assert not (place / "L.parquet").exists()
