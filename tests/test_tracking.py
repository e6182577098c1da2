"""Reference tracking: the profiles' closed forms, the ``[reference]`` table and its errors,
the laws that follow it (and those that ignore it), the Python Protocol's ``reference``
keyword, and the league's metrics accumulated by the compiled loop equal to the log's."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from segway_mj import scenario as scenario_mod
from segway_mj.cli import main
from segway_mj.controllers import reference as rf
from segway_mj.controllers.lqr import LQR
from segway_mj.evaluate import judge
from segway_mj.logs.mcap.read import read_signals
from segway_mj.native.workspace import NATIVE_METRICS
from segway_mj.scenario import Expect
from segway_mj.sim import simulate
from segway_mj.studies import league
from segway_mj.studies.metrics import metrics

TRACKING = ("lqr", "pid", "lqi", "ppc_outer", "mpc")
IGNORING = ("ppc", "smc", "hinf", "mrac")
# Native sums run in step order, numpy's pairwise: equal to a few ulps of the sum.
METRIC_RTOL = 1e-12

STEP_TOML = """\
name = "bad"
duration_s = 2.0

[reference]
kind = "position"

[[reference.segment]]
profile = "min_jerk"
value = 0.5
from_s = 0.2
duration_s = 1.0
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    return path


def short(name: str, duration: float, *sets: str, controller: str | None = None):
    return scenario_mod.load(name, [f"duration_s={duration}", *sets], controller=controller)


# ---------------------------------------------------------------- the profiles


def _layout(kind: str, *segments: rf.Segment) -> np.ndarray:
    return rf.region(rf.Reference(kind, segments), 0.5)


@pytest.mark.parametrize(
    "segment",
    [
        rf.Segment("ramp", rate=0.7, start=0.5, end=2.0),
        rf.Segment("min_jerk", value=1.3, start=0.4, end=2.9),
    ],
)
def test_each_profile_is_its_speed_integrated_and_its_integral_differentiated(segment):
    t = np.linspace(0.0, 4.0, 40_001)
    dt = t[1] - t[0]
    pos = np.array([rf.reference_at(_layout("position", segment), x) for x in t])
    speed = np.array([rf.reference_at(_layout("speed", segment), x) for x in t])
    # position kind: x_r = ∫ v_r dt, speed kind: x_r = ∫ v_r dt too (trapezoid rule, to
    # within its error at a ramp's corners: dt times the jump).
    for kind in (pos, speed):
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (kind[1:, 1] + kind[:-1, 1]) * dt)])
        np.testing.assert_allclose(kind[:, 0], integral, atol=1e-4)
    # The kinds are the same profile: a position's value is a speed's.
    np.testing.assert_array_equal(pos[:, 0], speed[:, 1])


def test_min_jerk_starts_and_ends_at_rest_and_reaches_its_value():
    p = _layout("position", rf.Segment("min_jerk", value=2.0, start=1.0, end=3.0))
    assert rf.reference_at(p, 1.0) == (0.0, 0.0)
    assert rf.reference_at(p, 3.0) == (2.0, 0.0)
    assert rf.reference_at(p, 2.0) == pytest.approx((1.0, 1.875 * 2.0 / 2.0))  # peak 15/8 a/D
    h = 1e-4  # zero acceleration at both ends: the speed is flat there
    assert abs(rf.reference_at(p, 1.0 + h)[1]) < 1e-6
    assert abs(rf.reference_at(p, 3.0 - h)[1]) < 1e-6


def test_segments_sum_and_a_step_holds_its_value():
    p = _layout(
        "speed",
        rf.Segment("step", value=0.4, start=1.0, end=1.0),
        rf.Segment("ramp", rate=-0.2, start=2.0, end=4.0),
    )
    assert rf.reference_at(p, 0.5) == (0.0, 0.0)
    x, v = rf.reference_at(p, 3.0)
    assert v == pytest.approx(0.4 - 0.2)
    assert x == pytest.approx(0.4 * 2.0 - 0.5 * 0.2 * 1.0)
    x, v = rf.reference_at(p, 6.0)
    assert v == pytest.approx(0.0, abs=1e-15)
    assert x == pytest.approx(0.4 * 5.0 - (0.5 * 0.2 * 4.0 + 0.4 * 2.0))


# ---------------------------------------------------------------- the table


def test_the_table_loads_and_survives_the_log_record(tmp_path):
    sc = scenario_mod.load(write(tmp_path, STEP_TOML))
    assert sc.reference == rf.Reference("position", (rf.Segment("min_jerk", 0.5, 0.0, 0.2, 1.2),))
    record = json.loads(json.dumps(sc.resolved()))
    assert scenario_mod.from_resolved(record).reference == sc.reference


def test_a_scenario_without_reference_or_metric_bounds_keeps_its_record():
    """Its run id (the hash of the record) is the one it had before these keys existed."""
    d = scenario_mod.load("paper-fig2").resolved()
    assert "reference" not in d
    assert not set(scenario_mod.METRIC_EXPECTS) & set(d["expect"])


@pytest.mark.parametrize(
    ("edit", "key", "rule"),
    [
        (('kind = "position"', 'kind = "angle"'), "reference.kind", "must be one of position"),
        (
            ('profile = "min_jerk"', 'profile = "sine"'),
            "reference.segment.0.profile",
            "must be one",
        ),
        (("value = 0.5\n", ""), "reference.segment.0.value", "is required for profile 'min_jerk'"),
        (("value = 0.5", "rate = 0.5"), "reference.segment.0.rate", "unknown key"),
        (
            ("from_s = 0.2", "from_s = 5.0"),
            "reference.segment.0.from_s",
            "must be in [0, duration_s",
        ),
        (("duration_s = 1.0", "duration_s = 0.0"), "reference.segment.0.duration_s", "must be > 0"),
        (
            ("[[reference.segment]]", "[reference.segment]"),
            "reference.segment",
            "must be a non-empty array",
        ),
        (("value = 0.5", 'value = "far"'), "reference.segment.0.value", "must be a number"),
    ],
)
def test_a_bad_reference_is_one_line_naming_file_line_and_key(tmp_path, capsys, edit, key, rule):
    path = write(tmp_path, STEP_TOML.replace(*edit))
    assert main(["run", str(path), "--no-log"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert f"{path}:" in err and f": {key}: {rule}" in err, err
    if key != "reference.segment":  # a table header where an array belongs has no key line
        assert re.search(rf"{re.escape(str(path))}:\d+: ", err), err
    assert not list(tmp_path.glob("*.mcap"))


def test_a_ramp_must_end_after_it_starts_and_tracking_bounds_need_a_reference(tmp_path):
    ramp = STEP_TOML.replace(
        'profile = "min_jerk"\nvalue = 0.5\nfrom_s = 0.2\nduration_s = 1.0',
        'profile = "ramp"\nrate = 0.5\nfrom_s = 1.0\nto_s = 1.0',
    )
    with pytest.raises(
        scenario_mod.ScenarioError, match=r"reference.segment.0.to_s: must be > from_s"
    ):
        scenario_mod.load(write(tmp_path, ramp))
    bare = 'name = "bad"\n[expect]\nmax_tracking_rms = 0.1\n'
    with pytest.raises(
        scenario_mod.ScenarioError,
        match=r"bad.toml:3: expect.max_tracking_rms: needs a \[reference\]",
    ):
        scenario_mod.load(write(tmp_path, bare))


# ---------------------------------------------------------------- the laws


@pytest.mark.parametrize("law", TRACKING)
def test_a_law_with_an_outer_loop_moves_one_metre_along_the_reference(law):
    run = simulate(short("track-step-1m", 10.0, controller=law), internals=False)
    assert run.status == "completed"
    assert run.stats.final_x == pytest.approx(1.0, abs=0.08)
    assert run.stats.metrics["tracking_rms"] < 0.35  # ignoring it: 0.85 m


@pytest.mark.parametrize("law", IGNORING)
def test_a_law_without_an_outer_loop_ignores_the_reference(law):
    sc = short("track-step-1m", 3.0, "initial.theta_deg=3.0", controller=law)
    with_ref = simulate(sc, internals=False)
    without = simulate(replace(sc, reference=None, expect=Expect()), internals=False)
    assert with_ref.stats.final_x == without.stats.final_x
    np.testing.assert_array_equal(with_ref.log["tau_cmd"], without.log["tau_cmd"])
    assert "x_ref" in with_ref.log and "x_ref" not in without.log


def test_the_reference_is_logged_with_its_units(tmp_path):
    out = tmp_path / "run.mcap"
    assert main(["run", "track-speed-ramp", "--set", "duration_s=9.0", "--mcap", str(out)]) in (
        0,
        1,
    )
    columns, units = read_signals(out)
    assert units["x_ref"] == "m" and units["v_ref"] == "m/s"
    t = np.arange(len(columns["v_ref"])) * 0.001
    expected = np.clip(0.5 * (t - 1.0), 0.0, 1.0) - np.clip(0.5 * (t - 6.0), 0.0, 1.0)
    np.testing.assert_allclose(columns["v_ref"], expected, atol=1e-12)


class _Follower:
    """A user PD law on tilt with a P outer loop on the wheel's error from the reference."""

    def __init__(self) -> None:
        self.seen: list[tuple[float, float, float]] = []

    def reset(self, *, control_period: float) -> None:
        self.seen.clear()

    def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate, *, reference=(0.0, 0.0)):
        self.seen.append((t, *reference))
        e, de = wheel_angle - reference[0], wheel_rate - reference[1]
        return 720.0 * theta + 210.0 * theta_dot + 2.5 * e + 5.0 * de


class _OldStyle:
    """Today's signature: no reference keyword; it must still be called as before."""

    def reset(self, *, control_period: float) -> None:
        pass

    def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):
        return 720.0 * theta + 210.0 * theta_dot


def test_a_user_controller_that_asks_for_the_reference_gets_the_logged_one():
    sc = short("track-step-1m", 3.0)
    follower = _Follower()
    run = simulate(sc, controller=follower)
    seen = np.array(follower.seen)
    r = sc.plant.r
    np.testing.assert_array_equal(seen[:, 0], run.log["t"])
    np.testing.assert_array_equal(seen[:, 1], run.log["x_ref"] / r)
    np.testing.assert_array_equal(seen[:, 2], run.log["v_ref"] / r)
    assert simulate(sc, controller=_OldStyle()).status == "completed"


def test_the_python_path_of_a_tracking_law_is_the_compiled_one_bit_for_bit():
    class PythonLQR(LQR):  # overriding __call__ runs it from Python
        def __call__(self, *args, **kwargs):
            return super().__call__(*args, **kwargs)

    sc = short("track-step-1m", 3.0)
    compiled = simulate(sc)
    lqr = scenario_mod.load("track-step-1m")  # the same design
    from segway_mj.sim import make_controller

    built, _ = make_controller(lqr)
    python = simulate(sc, controller=PythonLQR(built.K))
    np.testing.assert_array_equal(python.log["tau_cmd"], compiled.log["tau_cmd"])
    np.testing.assert_array_equal(python.log["x"], compiled.log["x"])


# ---------------------------------------------------------------- the metrics


@pytest.mark.parametrize(
    ("name", "law", "sets"),
    [
        ("track-step-1m", "lqr", ()),
        ("track-speed-ramp", "pid", ("duration_s=7.0",)),
        ("track-step-1m", "ppc_outer", ("duration_s=5.0",)),
        ("paper-fig2", "ppc", ("duration_s=6.0",)),
        ("motor-limits-fig2", "lqr", ("duration_s=6.0",)),
        ("noisy-imu-fig2", "lqi", ("duration_s=4.0",)),
        ("paper-fig7a", "hinf", ()),
    ],
)
def test_the_native_metrics_equal_those_of_the_log(name, law, sets):
    run = simulate(scenario_mod.load(name, list(sets), controller=law), internals=False)
    from_log = metrics(run).as_dict()
    native = run.stats.metrics
    assert set(native) == set(NATIVE_METRICS)
    for key in NATIVE_METRICS:
        a, b = from_log[key], native[key]
        if math.isnan(a) or math.isinf(a):
            assert a == b or (math.isnan(a) and math.isnan(b)), key
        else:
            assert b == pytest.approx(a, rel=METRIC_RTOL, abs=1e-300), key
    tracked = run.scenario.reference is not None
    assert math.isnan(native["tracking_rms"]) != tracked


def test_expect_bounds_on_metrics_are_judged(capsys):
    sc = short("track-step-1m", 6.0, "expect.max_iae_rad_s=0.01", "expect.max_tracking_rms=0.01")
    verdict = judge(simulate(sc, internals=False))
    assert not verdict.passed
    assert any(
        f.startswith("IAE of theta ") and f.endswith("> 0.010 rad·s") for f in verdict.failures
    )
    assert any(f.startswith("tracking RMS ") and f.endswith(" m") for f in verdict.failures)
    assert main(["run", "track-step-1m", "--set", "duration_s=6.0", "--set",
                 "expect.max_final_distance_m=0.5", "--no-log"]) == 1  # fmt: skip
    assert re.search(r"final distance 1\.\d+ m > 0\.500 m", capsys.readouterr().out)


def test_the_league_scores_tracking_error_where_there_is_a_reference():
    follow = {"balanced": True, "settle_time": 5.0, "iae": 0.2, "rms_tau": 10.0,
              "max_distance": 1.2, "tracking_rms": 0.15}  # fmt: skip
    ignore = {**follow, "settle_time": 0.0, "iae": 0.0, "rms_tau": 0.0, "max_distance": 0.0,
              "tracking_rms": 0.8}  # fmt: skip
    assert league.cost(follow) < league.cost(ignore)
    assert league.cost(follow) == pytest.approx(0.15 / league.TRACKING_SCALE + 0.2 + 0.1)
    plain = {**follow, "tracking_rms": math.nan}
    assert league.cost(plain) == pytest.approx(5.0 + 0.2 + 0.1 + 1.2)
    assert "[reference]" in league.SCORE_DEFINITION and "tracking" in league.SCORE_DEFINITION


def test_a_league_row_on_a_tracking_scenario_is_the_single_run():
    sc = short("track-step-1m", 4.0, controller="pid")
    row = league.run_job(league.Job("pid", "step", sc))
    run = simulate(sc, internals=False)
    assert row["tracking_rms"] == metrics(run).tracking_rms
    assert row["tracking_final"] == metrics(run).tracking_final
    assert row["final_distance"] == metrics(run).final_distance


def test_sweep_rows_carry_the_metrics_and_judge_their_bounds(tmp_path):
    from segway_mj.studies import sweep as sweep_mod

    spec = tmp_path / "moves.toml"
    spec.write_text(
        'name = "moves"\nbase = "track-step-1m"\n'
        'set = ["duration_s=6.0", "expect.max_final_distance_m=1.1"]\n'
        '[grid]\n"plant.m" = [60.0, 100.0]\n',
        encoding="utf-8",
    )
    out = tmp_path / "moves.parquet"
    assert main(["sweep", str(spec), "-o", str(out)]) in (0, 1)
    rows, _ = sweep_mod.read_results(out)
    assert len(rows) == 2
    for r in rows:
        assert {*NATIVE_METRICS, "final_distance"} <= set(r)
        sc = short("track-step-1m", 6.0, f"plant.m={r['plant.m']}")
        single = simulate(sc, keep_log=False)
        assert r["final_distance"] == abs(single.stats.final_x - sc.initial.x)
        failures = sweep_mod.expect_failures(r, sc.expect)
        assert r["passes_expect"] == (not failures)
        assert any(f.startswith("final distance 1.1") for f in failures) == (
            r["final_distance"] > 1.1
        )
