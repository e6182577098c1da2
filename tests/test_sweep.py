"""Sweeps: the batch engine against single runs, threads, a Dask cluster, resume, bad input."""

from __future__ import annotations

import math
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from segway_mj import scenario
from segway_mj.batch import simulate_batch
from segway_mj.cli import main
from segway_mj.evaluate import summarize
from segway_mj.sim import simulate
from segway_mj.studies import sweep as sweep_mod

SPEC = """
name = "small"
description = "a small test sweep"
base = "paper-fig2"
set = ["duration_s=6"]
chunk = 4

[grid]
"plant.m" = [40.0, 80.0, 120.0]
"initial.theta_deg" = [10.0, 20.0, 30.0]

[plot]
x = "plant.m"
y = "initial.theta_deg"
"""


def write(tmp_path: Path, text: str = SPEC, name: str = "small.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def same(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and math.isnan(va):
                assert isinstance(vb, float) and math.isnan(vb), k
            else:
                assert va == vb, (k, va, vb)


def test_batch_runs_equal_single_runs() -> None:
    names = ["paper-fig2", "paper-fig6b", "paper-fig7a", "tight-envelope-lqr", "torque-limit"]
    scs = [scenario.load(n) for n in names] + [
        scenario.load("paper-fig2", ["plant.m=120", "plant.l=1.2", "control_period_s=0.002"])
    ]
    for sc, b in zip(scs, simulate_batch(scs), strict=True):
        run = simulate(sc)
        s = summarize(run)
        assert b.status == run.status, sc.name
        assert b.settle_time == s.settle_time
        assert (b.first_violation if b.first_violation == b.first_violation else None) == (
            s.first_envelope_exit
        )
        assert b.max_theta_over_rho1 == pytest.approx(s.max_theta_over_rho1, rel=1e-9)
        assert b.nussbaum_sign_changes == s.nussbaum_sign_changes
        if run.status == "completed":
            assert b.peak_abs_tau == pytest.approx(s.peak_abs_tau, rel=1e-9)
            assert b.final_x == pytest.approx(s.final_x, rel=1e-9)
        else:  # a diverging law amplifies round-off: same event, same step
            assert b.failure_time == pytest.approx(run.events[0].t)
            assert b.reason == run.events[0].kind


def test_parallel_and_sequential_sweeps_are_identical(tmp_path: Path) -> None:
    spec = sweep_mod.load(write(tmp_path))
    seq = sweep_mod.run_sweep(
        spec, tmp_path / "seq.parquet", sweep_mod.local_runner(1), progress=False
    )
    par = sweep_mod.run_sweep(
        spec, tmp_path / "par.parquet", sweep_mod.local_runner(0), progress=False
    )
    assert seq["done"] == par["done"] == 9
    same(seq["rows"], par["rows"])
    rows, meta = sweep_mod.read_results(tmp_path / "par.parquet")
    same(rows, par["rows"])
    assert meta["segway_mj.complete"] == "true"
    assert {"plant.m", "initial.theta_deg", "settle_time", "envelope_kept"} <= set(rows[0])


def test_runs_started_while_the_sweep_is_validated_are_the_runs_it_keeps(
    tmp_path: Path,
) -> None:
    """The head start: the first chunks' runs start as their scenarios are made; the sweep
    takes those very runs (not run again) and its rows equal a sequential sweep's."""
    spec = sweep_mod.load(write(tmp_path))
    out = tmp_path / "early.parquet"
    runner = sweep_mod.local_runner(2)
    ids, made = sweep_mod.validated(spec, head_start=sweep_mod.head_start(runner, spec, out, 2))
    early = {i: runner._early[id(sc)][1] for i, sc in made.items()}
    assert len(early) == 9  # 9 runs: within the chunks a runner holds at once
    par = sweep_mod.run_sweep(spec, out, runner, progress=False, workers=2, ids=ids, made=made)
    assert not runner._early and all(f.done() for f in early.values())
    seq = sweep_mod.run_sweep(
        spec, tmp_path / "seq.parquet", sweep_mod.local_runner(1), progress=False
    )
    same(par["rows"], seq["rows"])
    for i, f in early.items():  # each row is its head-started run's summary
        assert par["rows"][i]["settle_time"] == f.result().settle_time
    # Nothing to start where the results file is already there (a resume), nor on one worker.
    assert sweep_mod.head_start(runner, spec, out, 2) is None
    one = sweep_mod.local_runner(1)
    sweep_mod.validated(spec, head_start=sweep_mod.head_start(one, spec, tmp_path / "n", 1))
    assert not one._early


def test_a_bad_run_late_in_a_sweep_stops_the_runs_started_and_writes_nothing(
    tmp_path: Path,
) -> None:
    """Runs of ten hours each start while the rest are validated; the tenth is invalid:
    exit 2 at once (the runs stopped, not waited for), one line, nothing written."""
    import subprocess
    import sys
    import time

    text = SPEC.replace('set = ["duration_s=6"]', 'set = ["duration_s=36000"]').replace(
        '"plant.m" = [40.0, 80.0, 120.0]', '"plant.m" = [40.0, 80.0, 120.0, -5.0]'
    )
    path = write(tmp_path, text)
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "segway_mj.cli", "sweep", str(path), "-o",
         str(tmp_path / "never.parquet"), "--workers", "2"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    took = time.monotonic() - start
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "plant.m" in proc.stderr and "> 0" in proc.stderr
    assert "at plant.m=-5.0, initial.theta_deg=10.0" in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.toml"]
    # A ten-hour run takes over a minute here: the nine started were stopped, not finished.
    assert took < 45, took


def test_a_dask_local_cluster_gives_the_local_results(tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    spec = sweep_mod.load(write(tmp_path))
    local = sweep_mod.run_sweep(
        spec, tmp_path / "local.parquet", sweep_mod.local_runner(1), progress=False
    )
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None, processes=True
    ) as cluster:
        code = main(
            [
                "sweep",
                str(write(tmp_path)),
                "--cluster",
                cluster.scheduler_address,
                "-o",
                str(tmp_path / "cluster.parquet"),
            ]
        )
    assert code == 0
    rows, _ = sweep_mod.read_results(tmp_path / "cluster.parquet")
    same(rows, local["rows"])


def test_resume_skips_what_is_there(tmp_path: Path) -> None:
    spec = sweep_mod.load(write(tmp_path))
    out = tmp_path / "r.parquet"
    full = sweep_mod.run_sweep(spec, out, sweep_mod.local_runner(0), progress=False)
    sweep_mod.write_results(out, spec, full["rows"][:5], complete=False)  # as if stopped
    again = sweep_mod.run_sweep(spec, out, sweep_mod.local_runner(0), progress=False)
    assert again["skipped"] == 5 and again["done"] == 9
    same(again["rows"], full["rows"])


def test_ctrl_c_keeps_the_finished_chunks(tmp_path: Path) -> None:
    spec = sweep_mod.load(write(tmp_path))
    inner = sweep_mod.local_runner(1)

    def interrupted(chunks, progressed):
        for n, item in enumerate(inner(chunks, progressed)):
            yield item
            if n == 0:
                raise KeyboardInterrupt

    out = tmp_path / "stopped.parquet"
    result = sweep_mod.run_sweep(spec, out, interrupted, progress=False)
    first = sweep_mod.chunk_size(spec, 9, 1, sweep_mod.scenarios(spec)[0].steps)
    assert 1 <= first < 9  # the spec's own ``chunk`` caps the chunk at 4
    assert result["interrupted"] and result["done"] == first  # the one finished chunk
    rows, meta = sweep_mod.read_results(out)
    assert len(rows) == first and meta["segway_mj.complete"] == "false"


def test_cli_sweep_prints_a_summary_and_draws_maps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, png = tmp_path / "s.parquet", tmp_path / "map.png"
    assert main(["sweep", str(write(tmp_path)), "-o", str(out), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "small: 9 runs" in text and "balanced inside rho1" in text
    assert png.read_bytes().startswith(b"\x89PNG") and png.stat().st_size > 20_000


def test_random_samples_are_seeded(tmp_path: Path) -> None:
    text = SPEC.split("[grid]")[0] + (
        '[random]\nsamples = 6\nseed = 3\n"plant.m" = [40.0, 120.0]\n"plant.l" = [0.6, 1.2]\n'
    )
    a = sweep_mod.load(write(tmp_path, text, "a.toml"))
    b = sweep_mod.load(write(tmp_path, text, "b.toml"))
    c = sweep_mod.load(write(tmp_path, text.replace("seed = 3", "seed = 4"), "c.toml"))
    assert a.points == b.points != c.points and len(a.points) == 6
    assert all(40.0 <= m <= 120.0 and 0.6 <= l <= 1.2 for m, l in a.points)
    result = sweep_mod.run_sweep(
        a, tmp_path / "a.parquet", sweep_mod.local_runner(1), progress=False
    )
    sweep_mod.plot(a, result["rows"], tmp_path / "a.png")  # samples: a scatter, not a grid
    assert (tmp_path / "a.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("name", sorted(sweep_mod.known_sweeps()))
def test_shipped_sweeps_validate(name: str) -> None:
    spec = sweep_mod.load(name)
    scs = sweep_mod.scenarios(spec)
    assert len(scs) == len(spec.points) >= 20
    assert spec.plot is not None


@pytest.mark.parametrize(
    ("edit", "mentions"),
    [
        (
            ('"plant.m" = [40.0, 80.0, 120.0]', '"plant.m" = [40.0]\n"plant.mass" = [40.0]'),
            ["plant.mass", "unknown key"],
        ),
        (('"plant.m" = [40.0, 80.0, 120.0]', '"plant.m" = []'), ["grid.plant.m", "non-empty"]),
        (('"plant.m" = [40.0, 80.0, 120.0]', '"plant.m" = [-5.0]'), ["plant.m", "> 0"]),
        (("chunk = 4", "chunk = 4\nbogus = 1"), ["bogus", "unknown key"]),
        (('base = "paper-fig2"', 'base = "no-such"'), ["unknown scenario"]),
    ],
)
def test_bad_sweeps_are_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: tuple[str, str], mentions: list[str]
) -> None:
    path = write(tmp_path, SPEC.replace(*edit))
    out = tmp_path / "never.parquet"
    assert main(["sweep", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("segway-mj: error:")
    for m in mentions:
        assert m in err, err
    assert not out.exists()


def test_zero_samples_and_unreachable_cluster_are_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = SPEC.split("[grid]")[0] + '[random]\nsamples = 0\n"plant.m" = [40.0, 120.0]\n'
    out = tmp_path / "never.parquet"
    assert main(["sweep", str(write(tmp_path, text)), "-o", str(out)]) == 2
    assert "random.samples" in capsys.readouterr().err
    assert (
        main(["sweep", str(write(tmp_path)), "--cluster", "tcp://127.0.0.1:9", "-o", str(out)]) == 2
    )
    err = capsys.readouterr().err
    assert "--cluster" in err and "cannot reach the scheduler" in err
    assert len(err.splitlines()) == 1
    assert not out.exists()


def test_batch_throughput_scales_the_rows_not_the_results() -> None:
    """The same run alone or among 16 others gives the same summary (no cross-talk)."""
    base = scenario.load("paper-fig2", ["duration_s=4"])
    others = [
        scenario.load("paper-fig2", ["duration_s=4", f"plant.m={40 + 5 * i}"]) for i in range(16)
    ]
    alone = simulate_batch([base])[0]
    together = simulate_batch([*others[:8], base, *others[8:]])[8]
    same([asdict(alone)], [asdict(together)])
    assert np.isfinite(alone.settle_time) or not alone.envelope_kept


def test_outcome_counts_add_up_and_never_go_negative(tmp_path: Path) -> None:
    text = SPEC.replace('base = "paper-fig2"', 'base = "tight-envelope-lqr"').replace(
        '"initial.theta_deg" = [10.0, 20.0, 30.0]', '"plant.tau_max" = [10.0, 20.0, 1000.0]'
    )
    spec = sweep_mod.load(
        write(tmp_path, text.replace('[plot]\nx = "plant.m"\ny = "initial.theta_deg"\n', ""))
    )
    result = sweep_mod.run_sweep(
        spec, tmp_path / "o.parquet", sweep_mod.local_runner(1), progress=False
    )
    kinds = [sweep_mod.outcome(r) for r in result["rows"]]
    assert len(kinds) == 9 and "diverged" in kinds and "left rho1" in kinds
    line = sweep_mod.summary_text(spec, result["rows"]).splitlines()[0]
    counts = [int(w) for w in line.replace(",", " ").split() if w.isdigit()]
    assert counts[0] == 9 and sum(counts[1:]) == 9 and min(counts) >= 0


def test_a_results_file_of_another_sweep_is_not_touched(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o.parquet"
    assert main(["sweep", str(write(tmp_path)), "-o", str(out)]) == 0
    before = out.read_bytes()
    other = write(tmp_path, SPEC.replace('name = "small"', 'name = "other"'), "other.toml")
    assert main(["sweep", str(other), "-o", str(out)]) == 2
    assert "holds the results of sweep 'small'" in capsys.readouterr().err
    assert out.read_bytes() == before


PD_SOURCE = """
class PD:
    def __init__(self, kp=1500.0, kd=400.0, kv=30.0):
        self.kp, self.kd, self.kv = kp, kd, kv

    def reset(self, *, control_period):
        pass

    def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):
        return self.kp * theta + self.kd * theta_dot + self.kv * wheel_rate
"""


def test_a_python_controller_sweeps_on_processes_like_single_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A module:Class controller: a process per core gives the rows of the sequential sweep,
    and each row is what `segway-mj run` of that point measures."""
    (tmp_path / "pd_law.py").write_text(PD_SOURCE, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    text = SPEC.replace(
        'set = ["duration_s=6"]', 'set = ["duration_s=3"]\ncontroller = "pd_law:PD"'
    )
    spec = sweep_mod.load(write(tmp_path, text))
    seq = sweep_mod.run_sweep(
        spec, tmp_path / "seq.parquet", sweep_mod.local_runner(1), progress=False
    )
    par = sweep_mod.run_sweep(
        spec, tmp_path / "par.parquet", sweep_mod.local_runner(2), progress=False
    )
    same(seq["rows"], par["rows"])
    assert all(r["status"] != "error" for r in seq["rows"]), seq["rows"]
    for sc, r in zip(sweep_mod.scenarios(spec), seq["rows"], strict=True):
        s = summarize(simulate(sc))
        assert (r["settle_time"], r["peak_abs_tau"]) == (s.settle_time, s.peak_abs_tau)


def test_a_run_that_cannot_be_designed_is_an_error_row(tmp_path: Path) -> None:
    """A design plant on which the LQR's Riccati equation has no solution, at one point of
    the grid: that row is an error that says why, and the other runs are done."""
    corner = ["M=1e-3", "l=1e-3", "r=1e-3", "Iw=1e5", "Ib=1e5"]
    corner = [f"controller.design_plant.{c}" for c in corner]
    text = f"""
name = "ill-posed"
base = "paper-fig6a"
controller = "lqr"
set = ["duration_s=1", {", ".join(f'"{c}"' for c in corner)}]

[grid]
"controller.design_plant.m" = [1e-3, 80.0]
"""
    spec = sweep_mod.load(write(tmp_path, text, "ill-posed.toml"))
    out = tmp_path / "o.parquet"
    rows = sweep_mod.run_sweep(spec, out, sweep_mod.local_runner(0), progress=False)["rows"]
    assert [r["controller.design_plant.m"] for r in rows] == [1e-3, 80.0]
    bad, good = rows
    assert bad["status"] == "error" and "no LQR design" in bad["reason"], bad
    assert not bad["passes_expect"]
    assert good["status"] != "error"


def test_unwritable_outputs_fail_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import time

    start = time.monotonic()
    assert (
        main(
            [
                "sweep",
                str(write(tmp_path)),
                "-o",
                str(tmp_path / "o.parquet"),
                "--plot",
                "/proc/segway-mj/map.png",
            ]
        )
        == 2
    )
    assert main(["sweep", str(write(tmp_path)), "-o", "/proc/segway-mj/o.parquet"]) == 2
    assert main(["figures", "--fast", "--out", "/proc/segway-mj"]) == 2
    assert time.monotonic() - start < 5.0  # nothing was simulated
    assert not (tmp_path / "o.parquet").exists()
    assert capsys.readouterr().err.count("cannot write there") == 3


# ---------------------------------------------------------------- [expect] in the results


def test_the_sweep_verdict_agrees_with_judge() -> None:
    """The same scenarios judged from a single run (``evaluate.judge``) and from what a sweep
    keeps of it (``sweep.expect_failures``): the same pass/fail, the same reasons."""
    from segway_mj.evaluate import judge

    cases = [
        ("paper-fig2", "ppc"),  # passes
        ("paper-fig2", "lqr"),  # peak |tau| over its bound
        ("paper-fig6b", "ppc"),  # diverges
        ("tight-envelope-lqr", "lqr"),  # leaves rho1
        ("tilt45-zeta1", "lqr"),
        ("torque-limit", "lqr"),  # falls
        ("paper-fig7a", "lqr"),
    ]
    scs = [scenario.load(n, controller=c) for n, c in cases]
    verdicts = []
    for sc, b in zip(scs, simulate_batch(scs), strict=True):
        single = judge(simulate(sc))
        failures = sweep_mod.expect_failures(b, sc.expect)
        assert single.passed == (not failures), (sc.name, single.failures, failures)
        assert len(single.failures) == len(failures), sc.name
        for mine, theirs in zip(failures, single.failures, strict=True):
            assert theirs.startswith(mine), (mine, theirs)  # judge adds the event's detail
        verdicts.append(single.passed)
    assert True in verdicts and False in verdicts


def test_results_carry_the_expect_verdict_and_the_summary_counts_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.parquet"
    assert main(["sweep", str(write(tmp_path)), "-o", str(out)]) == 0
    rows, _ = sweep_mod.read_results(out)
    base = scenario.load("paper-fig2", ["duration_s=6"]).expect
    for r in rows:
        failures = sweep_mod.expect_failures(r, base)
        assert r["passes_expect"] == (not failures)
        assert r["expect_failures"] == "; ".join(failures)
        assert r["settle_band"] == base.settle_band
    met = sum(r["passes_expect"] for r in rows)
    assert 0 < met < len(rows)  # some balanced runs miss the bounds (the 120 kg rider)
    text = capsys.readouterr().out
    assert f"[expect] of paper-fig2: {met} of 9 runs meet it, {9 - met} miss it" in text


def test_the_outcome_map_shows_the_expect_verdict_and_the_settle_band(tmp_path: Path) -> None:
    text = SPEC.replace(
        'set = ["duration_s=6"]', 'set = ["duration_s=6", "expect.settle_band_deg=2"]'
    )
    spec = sweep_mod.load(write(tmp_path, text))
    result = sweep_mod.run_sweep(
        spec, tmp_path / "o.parquet", sweep_mod.local_runner(1), progress=False
    )
    classes = {sweep_mod.map_class(r) for r in result["rows"]}
    assert {0, 1} <= classes  # balanced runs both meeting and missing [expect]
    fig = sweep_mod.draw_map(spec, result["rows"])
    try:
        (legend,) = fig.legends
        labels = [t.get_text() for t in legend.get_texts()]
        assert [lab.rsplit(" (", 1)[0] for lab in labels] == [c for c, _ in sweep_mod.MAP_CLASSES]
        counts = [int(lab.rsplit("(", 1)[1].rstrip(")")) for lab in labels]
        assert sum(counts) == 9
        bars = [ax.get_ylabel() for ax in fig.axes if "settle time" in ax.get_ylabel()]
        assert bars and all("|θ| < 2°" in b for b in bars), bars
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


# ---------------------------------------------------------------- bad --cluster / --plot


@pytest.mark.parametrize(
    ("flags", "mentions"),
    [
        (["--cluster", "garbage"], ["--cluster: garbage:", "tcp://HOST:PORT"]),
        (["--cluster", "http://127.0.0.1:8786"], ["--cluster:", "not http://"]),
        (["--cluster", "tcp://127.0.0.1:70000"], ["port 1-65535"]),
        (["--plot", "out.xyz"], ["--plot: out.xyz:", "'.xyz' is not one", "png"]),
        (["--plot", "out"], ["--plot: out:", "has none"]),
    ],
)
def test_bad_cluster_and_plot_fail_before_any_run(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    flags: list[str],
    mentions: list[str],
) -> None:
    import time

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "never.parquet"
    start = time.monotonic()
    assert main(["sweep", str(write(tmp_path)), "-o", str(out), *flags]) == 2
    assert time.monotonic() - start < 5.0  # nothing was simulated (9 runs take longer)
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("segway-mj: error:"), err
    for m in mentions:
        assert m in err, err
    assert "Traceback" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == [tmp_path / "small.toml"]


def test_a_folder_given_as_plot_gets_a_named_file_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "maps"
    folder.mkdir()
    args = ["sweep", str(write(tmp_path)), "-o", str(tmp_path / "o.parquet"), "--plot"]
    assert main([*args, str(folder)]) == 0
    printed = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("map ")]
    assert printed == [f"map               {folder / 'small.png'}"]
    assert (folder / "small.png").read_bytes().startswith(b"\x89PNG")
    assert sorted(p.name for p in folder.iterdir()) == ["small.png"]  # no .partial left
    assert not (tmp_path / "maps.png").exists()
    # A path that is neither a file nor a folder (a FIFO) is refused before any run.
    fifo = tmp_path / "map.png"
    os.mkfifo(fifo)
    assert main([*args, str(fifo)]) == 2
    err = capsys.readouterr().err
    assert "--plot" in err and "not a regular file" in err and len(err.splitlines()) == 1


# ---------------------------------------------------------------- resuming an edited sweep


def test_an_edited_sweep_refuses_to_drop_the_runs_it_would_lose(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o.parquet"
    assert main(["sweep", str(write(tmp_path)), "-o", str(out)]) == 0
    before = out.read_bytes()
    capsys.readouterr()
    edited = write(tmp_path, SPEC.replace("duration_s=6", "duration_s=5"))  # same name
    assert main(["sweep", str(edited), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1, err
    for m in (str(out), "holds 9 of 9 runs", 'set was ["duration_s=6"], now ["duration_s=5"]'):
        assert m in err, err
    assert "use another -o, or delete the file" in err
    assert out.read_bytes() == before


def test_an_extended_sweep_resumes_keeping_every_run_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o.parquet"
    assert main(["sweep", str(write(tmp_path)), "-o", str(out)]) == 0
    first, _ = sweep_mod.read_results(out)
    capsys.readouterr()
    wider = SPEC.replace(
        '"plant.m" = [40.0, 80.0, 120.0]', '"plant.m" = [40.0, 80.0, 100.0, 120.0]'
    )
    assert main(["sweep", str(write(tmp_path, wider)), "-o", str(out)]) == 0
    cap = capsys.readouterr()
    assert "(12 of 12 runs, 9 already there)" in cap.out
    assert "the sweep file changed" in cap.err and "its 9 runs are still in the sweep" in cap.err
    rows, meta = sweep_mod.read_results(out)
    kept = {r["run_id"]: r for r in rows}
    assert meta["segway_mj.complete"] == "true" and len(rows) == 12
    same([kept[r["run_id"]] for r in first], first)


def test_an_output_that_is_not_a_regular_file_is_refused_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder, fifo = tmp_path / "out.parquet", tmp_path / "pipe.parquet"
    folder.mkdir()
    os.mkfifo(fifo)
    for target in (folder, fifo):
        assert main(["sweep", str(write(tmp_path)), "-o", str(target)]) == 2
        err = capsys.readouterr().err
        assert f"-o: {target}: is a " in err and "not a regular file" in err
        assert len(err.splitlines()) == 1
    assert list(folder.iterdir()) == [] and fifo.is_fifo()


def test_a_thread_reusing_its_mjdata_across_plants_gives_bit_identical_runs() -> None:
    """A sweep's thread steps every plant with one MjData (as MuJoCo's rollout does): each
    run equals the same run with an MjData of its own, on plants that differ in every
    parameter, in any order, with the torque limit on and off."""
    import threading

    from segway_mj.batch import compiled_law, run_compiled

    rng = np.random.default_rng(7)
    scs = [
        scenario.load(
            "paper-fig2",
            [
                "duration_s=1.5",
                f"plant.m={rng.uniform(40, 120):.3f}",
                f"plant.M={rng.uniform(5, 20):.3f}",
                f"plant.l={rng.uniform(0.5, 1.2):.3f}",
                f"plant.r={rng.uniform(0.15, 0.35):.3f}",
                f"plant.Ib={rng.uniform(5, 40):.3f}",
                f"plant.Iw={rng.uniform(0.1, 0.6):.3f}",
                f"initial.theta_deg={rng.uniform(-30, 30):.3f}",
                *([f"plant.tau_max={rng.uniform(100, 400):.1f}"] if k % 2 else []),
            ],
        )
        for k in range(8)
    ]

    def alone(sc: scenario.Scenario) -> dict:
        out: dict = {}
        thread = threading.Thread(
            target=lambda: out.update(asdict(run_compiled(sc, compiled_law(sc))))
        )
        thread.start()  # a new thread: a new MjData
        thread.join()
        return out

    reused = [asdict(run_compiled(sc, compiled_law(sc))) for sc in scs + scs[::-1]]
    fresh = [alone(sc) for sc in scs + scs[::-1]]
    np.testing.assert_equal(reused, fresh)  # NaN equals NaN; every other field bit for bit
    assert len({r["final_x"] for r in reused}) == len(scs)  # the plants did differ


def test_the_summary_and_the_map_read_from_the_file_equal_those_of_the_rows(
    tmp_path: Path,
) -> None:
    """The CLI prints and draws from the results file, a batch of rows at a time: the same
    text and the same image as from every row in memory, across batch boundaries."""
    from segway_mj.studies.results import iter_rows

    spec = sweep_mod.load(write(tmp_path, SPEC.replace("duration_s=6", "duration_s=1.5")))
    out = tmp_path / "s.parquet"
    result = sweep_mod.run_sweep(spec, out, sweep_mod.local_runner(1), progress=False)
    rows = result["rows"]
    text = sweep_mod.summary_text(spec, rows)
    assert sweep_mod.summary_text(spec, iter_rows(out, batch_size=2)) == text
    assert f"{len(rows)} runs" in text
    images = []
    for source in (rows, iter_rows(out, batch_size=4)):
        fig = sweep_mod.draw_map(spec, source)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba()).copy())
    np.testing.assert_array_equal(images[0], images[1])
    fresh = sweep_mod.run_sweep(spec, tmp_path / "t.parquet", sweep_mod.local_runner(1),
                                progress=False, rows=False)  # fmt: skip
    assert fresh["rows"] == [] and fresh["done"] == len(rows)  # run, written, not read back


def test_scenarios_kept_from_validation_give_the_rows_of_scenarios_made_again(
    tmp_path: Path,
) -> None:
    spec = sweep_mod.load(write(tmp_path, SPEC.replace("duration_s=6", "duration_s=1.5")))
    ids, made = sweep_mod.validated(spec)
    assert ids == sweep_mod.run_ids(spec) and sorted(made) == list(range(len(spec.points)))
    assert sweep_mod.validated(spec, keep=len(spec.points) - 1)[1] == {}  # too many: none kept
    kept = sweep_mod.run_sweep(spec, tmp_path / "a.parquet", sweep_mod.local_runner(0),
                               progress=False, workers=2, ids=ids, made=made)  # fmt: skip
    again = sweep_mod.run_sweep(spec, tmp_path / "b.parquet", sweep_mod.local_runner(0),
                                progress=False, workers=2, ids=ids, made={})  # fmt: skip
    same(kept["rows"], again["rows"])
    assert made == {}  # each kept scenario was handed to its run and let go


def test_the_merge_one_piece_at_a_time_writes_the_table_of_the_merge_in_memory(
    tmp_path: Path,
) -> None:
    """A previous run's rows and parts finished out of order, merged one piece at a time,
    give the very table (columns, types, order, metadata) of the merge in memory; pieces that
    interleave are merged in memory, in run order."""
    import shutil

    import pyarrow.parquet as pq

    from segway_mj.studies import results

    spec = sweep_mod.load(write(tmp_path, SPEC.replace("duration_s=6", "duration_s=1")))
    full = sweep_mod.run_sweep(spec, tmp_path / "full.parquet", sweep_mod.local_runner(1),
                               progress=False)  # fmt: skip
    rows, ids = full["rows"], [r["run_id"] for r in full["rows"]]
    order = {rid: i for i, rid in enumerate(ids)}
    old = [{k: v for k, v in r.items() if k != "expect_failures"} for r in rows[:3]]
    tables = {}
    for stream in (True, False):
        folder = tmp_path / str(stream)
        folder.mkdir()
        out = folder / "s.parquet"
        sweep_mod.write_results(out, spec, old, complete=False)  # a file older than a column
        for piece in (rows[6:9], rows[3:6]):  # the later chunk finished first
            results.write_part(out, piece)
        assert sweep_mod.merge_results(out, spec, order, stream=stream) == 9
        assert not sweep_mod.parts_dir(out).exists()
        tables[stream] = pq.read_table(out)
    assert tables[True].schema.equals(tables[False].schema, check_metadata=True)
    np.testing.assert_equal(tables[True].to_pylist(), tables[False].to_pylist())  # NaN == NaN
    assert tables[True].column("run_id").to_pylist() == ids[:9]
    assert tables[True].schema.metadata[b"segway_mj.complete"] == b"true"

    out = tmp_path / "mixed.parquet"
    for piece in (rows[0:9:2], rows[1:9:2]):  # interleaved: merged in memory
        results.write_part(out, piece)
    assert results.merge_in_order(out, "run_id", order, lambda n: {}) is None
    assert sweep_mod.parts_dir(out).is_dir()  # nothing written, nothing removed
    sweep_mod.merge_results(out, spec, order)
    assert pq.read_table(out).column("run_id").to_pylist() == ids[:9]
    shutil.rmtree(sweep_mod.parts_dir(out), ignore_errors=True)


def test_sweep_rows_carry_the_single_runs_league_metrics(tmp_path: Path) -> None:
    from segway_mj.native.workspace import NATIVE_METRICS

    spec = sweep_mod.load(write(tmp_path))
    rows = sweep_mod.run_sweep(
        spec, tmp_path / "m.parquet", sweep_mod.local_runner(2), progress=False
    )["rows"]
    assert len(rows) == 9
    for sc, r in zip(sweep_mod.scenarios(spec), rows, strict=True):
        one = simulate(sc).stats.metrics
        for k in NATIVE_METRICS:
            a, b = r[k], one[k]
            assert a == b or (math.isnan(a) and math.isnan(b)), (k, a, b)
        assert r["iae"] > 0.0 and r["mech_energy"] > 0.0  # measured, not the NaN default


def test_a_short_sweep_is_one_chunk_and_its_part_becomes_the_results_file(tmp_path: Path) -> None:
    """Without a ``chunk`` key a chunk carries at least MIN_CHUNK_STEPS physics steps: a
    sweep of 9 short runs is one part, written with the results file's metadata, and the
    merge renames it (the same rows and metadata a merge of several parts gives)."""
    text = SPEC.replace("chunk = 4\n", "")
    spec = sweep_mod.load(write(tmp_path, text, "one.toml"))
    steps = sweep_mod.scenarios(spec)[0].steps
    assert sweep_mod.chunk_size(spec, 9, 2, steps) == 9
    assert sweep_mod.chunk_size(spec, 9, 2) == 2  # no floor without the runs' length
    # Many long runs still come in about four chunks per worker, each under the cap.
    assert sweep_mod.chunk_size(spec, 4096, 2, 20_000) == spec.chunk
    assert sweep_mod.chunk_size(spec, 4096, 2, 100) == spec.chunk
    from segway_mj.studies import results as store  # where run_sweep looks write_part up

    parts: list[int] = []
    real = store.write_part

    def counted(*args, **kwargs):
        parts.append(real(*args, **kwargs))
        return parts[-1]

    one, several = tmp_path / "one.parquet", tmp_path / "several.parquet"
    store.write_part = counted
    try:
        result = sweep_mod.run_sweep(spec, one, sweep_mod.local_runner(2), progress=False)
    finally:
        store.write_part = real
    assert len(parts) == 1 and result["done"] == 9
    assert not sweep_mod.parts_dir(one).exists()
    chunked = sweep_mod.load(write(tmp_path, SPEC, "several.toml"))
    again = sweep_mod.run_sweep(chunked, several, sweep_mod.local_runner(2), progress=False)
    rows, meta = sweep_mod.read_results(one)
    rows2, meta2 = sweep_mod.read_results(several)
    assert meta["segway_mj.complete"] == meta2["segway_mj.complete"] == "true"
    assert meta["segway_mj.runs"] == "9"
    assert [r["run_id"] for r in rows] == [r["run_id"] for r in rows2]
    same(result["rows"], again["rows"])


def test_a_run_that_never_settled_reads_never_in_the_reasons_and_the_summary() -> None:
    """A settle time that is infinite is 'never ≤ bound', and the summary counts it as a
    missed settle time (it read 'settle time inf s > in N')."""
    from segway_mj.scenario import Expect

    expect = Expect(max_settle_time=4.0)
    row = {
        "diverged": False, "status": "completed", "envelope_kept": True, "settle_time": math.inf,
        "max_abs_theta": 0.1, "final_theta": 0.0, "peak_abs_tau": 10.0, "final_v": 0.0,
        "reason": "", "failure_time": math.nan,
    }  # fmt: skip
    failures = sweep_mod.expect_failures(row, expect)
    assert failures == ["settle time never ≤ 4.000 s (band 1.00 deg)"]
    assert sweep_mod.failure_kinds({"expect_failures": failures[0]}) == ["settle time"]
    slow = {**row, "settle_time": 5.0}
    assert sweep_mod.expect_failures(slow, expect)[0].startswith("settle time 5.000 s > 4.000 s")
    assert sweep_mod.failure_kinds({"expect_failures": "; ".join(failures * 2)}) == [
        "settle time", "settle time"
    ]  # fmt: skip
