"""The league: its numbers are the single runs' numbers, a bad controller ranks last, a
stopped league resumes, bad input is one line; the metrics obey the physics."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from engine import on_the_lock
from reliability import FINISH_S, kill_quietly, popen, wait_for

from segway_mj import scenario
from segway_mj.dynamics import PlantParams
from segway_mj.sim import simulate
from segway_mj.studies import league
from segway_mj.studies.metrics import metrics

ROOT = Path(__file__).resolve().parent.parent

BAD_LAW = '''
class Weak:
    """Too little tilt gain to hold the body up: it falls."""

    def reset(self, *, control_period):
        pass

    def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):
        return 50.0 * theta
'''


def _suite(tmp_path: Path, runs: str) -> Path:
    path = tmp_path / "mini.toml"
    path.write_text('description = "two runs"\n' + runs, encoding="utf-8")
    return path


MINI = """
[[run]]
scenario = "paper-fig6a"
set = ["duration_s=4.0"]

[[run]]
scenario = "paper-fig2"
label = "heavy"
set = ["duration_s=4.0", "plant.m=100.0"]
"""


def test_league_rows_equal_single_runs_and_a_bad_controller_ranks_last(tmp_path, monkeypatch):
    (tmp_path / "weak_law.py").write_text(BAD_LAW, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    suite = league.load_suite(_suite(tmp_path, MINI))
    entrants = league.parse_entrants("pid,lqr,weak_law.py:Weak")
    rows, interrupted = league.run_league(league.jobs(suite, entrants), workers=2)
    assert not interrupted and len(rows) == 6
    for row in rows:
        if row["controller"] == "Weak":  # a module:Class is labelled by its class name
            continue
        base, sets = (
            ("paper-fig6a", ["duration_s=4.0"])
            if row["scenario"] == "paper-fig6a"
            else ("paper-fig2", ["duration_s=4.0", "plant.m=100.0"])
        )
        run = simulate(scenario.load(base, sets, controller=row["controller"]))
        single = metrics(run).as_dict()
        for key, value in single.items():
            assert row[key] == value or (math.isnan(row[key]) and math.isnan(value)), key
        assert row["status"] == run.status
    table = league.standings(rows)
    assert table[-1]["controller"] == "Weak"
    assert table[-1]["balanced"] == 0 and table[-1]["score"] == 0.0
    weak = [r for r in rows if r["controller"] == "Weak"]
    assert all(r["status"] == "diverged" and r["reason"].startswith("fell") for r in weak)
    text = league.markdown(suite, rows)
    assert text.index("| pid |") < text.index("| Weak |")
    assert league.SCORE_DEFINITION[1:40] in text


def test_work_done_by_the_motor_is_the_change_of_mechanical_energy():
    """With no friction in the planar model, ∫τ·ω dt (ω the motor's speed) equals the change
    of kinetic + potential energy; the metric's ∫|τ·ω| dt is at least that."""
    sc = scenario.load("paper-fig2", ["duration_s=5.0"])
    run = simulate(sc)
    log = run.log
    p: PlantParams = sc.plant
    omega = log["wheel_rate"] - log["theta_dot"]
    # Each torque is held over a period while ω moves: τ_k times the mean ω of the period.
    work = float(np.sum(log["tau"][:-1] * 0.5 * (omega[:-1] + omega[1:])) * sc.control_period)

    def energy(i: int) -> float:
        th, thd, wd = log["theta"][i], log["theta_dot"][i], log["wheel_rate"][i]
        kinetic = 0.5 * (p.m11 * wd**2 + 2 * p.m12 * math.cos(th) * wd * thd + p.m22 * thd**2)
        return kinetic + p.Gb * math.cos(th)

    change = energy(len(log["t"]) - 1) - energy(0)
    assert change > 30.0  # the body was lifted from 20° to upright
    assert work == pytest.approx(change, rel=0.005)
    assert metrics(run).mech_energy >= abs(change)


def test_a_stopped_league_resumes_without_losing_or_repeating_a_run(tmp_path):
    suite = _suite(
        tmp_path,
        "".join(
            f'\n[[run]]\nscenario = "paper-fig6a"\nlabel = "r{i}"\n'
            f'set = ["duration_s=6.0", "initial.theta_deg={2 + i}.0"]\n'
            for i in range(8)
        ),
    )
    out = tmp_path / "league.parquet"
    cmd = [
        sys.executable, "-m", "segway_mj.cli", "league", "--suite", str(suite),
        "--controllers", "mpc,pid", "--workers", "1", "-o", str(out),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = popen(  # SIGINT, SIGTERM and SIGHUP at their defaults, whatever the shell ignores
        cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    parts = league.parts_dir(out)
    try:
        wait_for(
            lambda: len(list(parts.glob("*.parquet"))) >= 2,
            "the league never finished 2 parts",
            proc,
            poll=0.1,
        )
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=FINISH_S)
    finally:
        kill_quietly(proc)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert b"resume" in err
    first = pq.read_table(out)
    assert first.schema.metadata[b"segway_mj.complete"] == b"false"
    kept = first.num_rows
    assert 2 <= kept < 16 and not parts.exists()
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, timeout=2 * FINISH_S)
    assert done.returncode == 0, done.stderr
    final = pq.read_table(out)
    assert final.num_rows == 16
    assert final.schema.metadata[b"segway_mj.complete"] == b"true"
    keys = list(
        zip(
            final.column("controller").to_pylist(),
            final.column("scenario").to_pylist(),
            strict=True,
        )
    )
    assert len(set(keys)) == 16
    by_key = {(r["controller"], r["scenario"]): r for r in final.to_pylist()}
    for r in first.to_pylist():  # what the stopped league kept is in the final table, as is
        kept_row = by_key[(r["controller"], r["scenario"])]
        assert kept_row.keys() == r.keys()
        for k, v in r.items():  # NaN (no reference: no tracking error) equals NaN here
            assert kept_row[k] == v or (v != v and kept_row[k] != kept_row[k]), k


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--suite", "nope"], "nope: suite: unknown suite"),
        (["--controllers", "ppc,warp"], "--controllers: warp: not a built-in law"),
        (["--controllers", "ppc,ppc"], "a controller is listed twice"),
        (["--workers", "-1"], "--workers: -1: must be >= 0"),
        (["--cluster", "tcp://127.0.0.1:9"], "--cluster: tcp://127.0.0.1:9: cannot reach"),
        (["--cluster", "udp://h:1"], "--cluster: udp://h:1: expected a Dask scheduler"),
    ],
)
def test_bad_league_input_is_one_line_and_exit_2(args, needle, tmp_path, capsys):
    from segway_mj.cli import main

    assert main(["league", "-o", str(tmp_path / "x.parquet"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "x.parquet").exists()


def test_a_suite_with_a_bad_entry_names_the_file_and_key(tmp_path):
    path = _suite(tmp_path, '\n[[run]]\nscenario = "paper-fig2"\nset = ["plant.m=-1"]\n')
    with pytest.raises(scenario.ScenarioError) as exc:
        league.load_suite(path)
    assert str(path) in str(exc.value) and "run.0" in str(exc.value)
    assert "plant.m" in str(exc.value)
    odd = _suite(tmp_path, '\n[[run]]\nscenario = "paper-fig2"\nspeed = 3\n')
    with pytest.raises(scenario.ScenarioError, match=r"run\.0\.speed: unknown key"):
        league.load_suite(odd)


def test_shipped_suites_load():
    for name in ("paper", "robustness"):
        suite = league.load_suite(name)
        assert len(suite.runs) >= 7


def test_the_docs_league_table_is_current():
    on_the_lock()
    suite = league.load_suite("paper")
    rows, _ = league.run_league(league.jobs(suite, league.parse_entrants(",".join(league.LAWS))))
    page = (ROOT / "docs" / "league.md").read_text(encoding="utf-8")
    assert league.markdown(suite, rows) in page, "run: python tools/refresh_docs.py --tables"


def test_the_region_of_attraction_is_mirror_symmetric_and_shrinks_with_a_weak_motor():
    """The plant and the laws are odd: a start (θ, θ') is recovered exactly when (−θ, −θ')
    is. A 50 N·m motor recovers from fewer starts than an unlimited one."""
    from segway_mj.studies import robustness

    grid = {"thetas_deg": (-60, -30, 0, 30, 60), "rates_deg_s": (-100, 0, 100), "duration": 6.0}
    (pid,) = league.parse_entrants("pid")
    free = robustness.region_of_attraction(pid, **grid)
    assert np.array_equal(free.recovered, free.recovered[::-1, ::-1])
    weak = league.Entrant("pid-50", "pid", ("plant.tau_max=50.0",))
    limited = robustness.region_of_attraction(weak, **grid)
    assert limited.share < free.share
    assert not np.any(limited.recovered & ~free.recovered)


def test_bisection_finds_the_threshold_and_margins_order_the_laws():
    from segway_mj.studies import robustness

    assert robustness.bisect(lambda v: v <= 3.7, 0.0, 10.0, steps=20) == pytest.approx(
        3.7, abs=1e-4
    )
    assert math.isnan(robustness.bisect(lambda v: False, 0.0, 1.0))
    (pid,) = league.parse_entrants("pid")
    tilt = robustness.MARGINS[0]
    largest = robustness.margin(pid, tilt, steps=6)
    step = (tilt.high - tilt.low) / 2**6
    # The run at the margin recovers; one step beyond it does not.
    ok = robustness._run([robustness._load(pid, tilt.base, [f"{tilt.key}={largest!r}"])], 1)
    beyond = largest + step
    fails = robustness._run([robustness._load(pid, tilt.base, [f"{tilt.key}={beyond!r}"])], 1)
    assert ok == [True] and fails == [False]
