"""The closed loop: scenarios keep their envelopes, runs are reproducible and symmetric."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from segway_mj import scenario
from segway_mj.evaluate import judge, summarize
from segway_mj.sim import STATE_FIELDS, ControllerError, RunResult, simulate

CI = [n for n, p in scenario.known_scenarios().items() if "ci" in scenario.load(p).tags]
KNOWN_FAILURES = [
    n for n, p in scenario.known_scenarios().items() if "known-failure" in scenario.load(p).tags
]


def short(name: str, seconds: float, *overrides: str) -> scenario.Scenario:
    return scenario.load(name, [f"duration_s={seconds}", *overrides])


@pytest.mark.parametrize("name", CI)
def test_ci_scenario_keeps_rho1_at_every_physics_step_and_meets_expect(name):
    sc = scenario.load(name)
    run = simulate(sc)
    assert run.status == "completed"
    assert run.stats.steps == sc.steps  # every physics step (and the final state) was checked
    assert run.stats.first_envelope_exit is None and run.stats.max_theta_over_rho1 < 1.0
    verdict = judge(run)
    assert verdict.passed, verdict.failures
    for name_ in STATE_FIELDS:
        assert np.all(np.isfinite(run.log[name_])), name_


@pytest.mark.parametrize("name", KNOWN_FAILURES)
def test_known_failures_fail_with_a_reason_and_a_time(name):
    """A known failure fails; one judged by its ensemble fails its share (a copy of it may
    pass: on MuJoCo 4.0.1 bumpy-ground-2cm's first copy does), every failing copy named."""
    from segway_mj.ensemble import copies

    sc = scenario.load(name)
    verdicts = [judge(simulate(c)) for c in copies(sc, sc.expect.ensemble)]
    assert sum(v.passed for v in verdicts) / len(verdicts) < sc.expect.min_pass_share
    reasons = ("torque_diverged at t = ", "fell at t = ", "left the rho1 envelope at t = ")
    for verdict in verdicts:
        if not verdict.passed:
            assert any(f.startswith(reasons) for f in verdict.failures), verdict.failures


def test_45_degrees_with_zeta0_zero_diverges_cleanly_near_9_s():
    run = simulate(scenario.load("paper-fig6b"))
    assert run.status == "diverged"
    kinds = {e.kind for e in run.events}
    assert kinds & {"torque_diverged", "fell", "simulation_unstable"}
    t_div = min(e.t for e in run.events if e.kind in ("torque_diverged", "fell"))
    assert 5.0 < t_div < 12.0  # the independent reproduction: near 9 s
    assert run.log["nussbaum"][0] == 0.0 and np.any(run.log["nussbaum"] < 0)  # N(ζ) flipped
    for name in STATE_FIELDS:
        assert np.all(np.isfinite(run.log[name])), name  # every logged row is a real state


def test_the_envelope_check_fails_when_theta_leaves_rho1():
    run = simulate(scenario.load("tight-envelope-lqr"))
    s = summarize(run)
    assert run.status == "completed" and s.max_theta_over_rho1 > 1.0
    assert s.first_envelope_exit is not None
    assert any("left the rho1 envelope" in f for f in judge(run).failures)


def test_envelope_is_checked_between_control_steps():
    """A spike of one physics step inside a held control period is caught: the compiled
    statistics see every physics step, and the verdict names the step."""
    from segway_mj.controllers import PPC
    from segway_mj.controllers.ppc import rho
    from segway_mj.native import kernel, workspace

    sc = short("paper-fig6a", 1.0, "control_period_s=0.005")
    run = simulate(sc)
    assert len(run.log["t"]) == sc.steps // 5
    assert summarize(run).first_envelope_exit is None
    ws = workspace.build(sc, PPC().compiled(), nbody=3, nv=3, chassis=1)
    g = sc.controller.ppc
    k_spike = 502  # not a multiple of the hold of 5
    for k in range(sc.steps + 1):
        bound = rho(g.rho1_0, g.rho1_inf, g.l1, k * sc.timestep)
        kernel.observe(ws, k, (1.01 if k == k_spike else 0.5) * bound)
    ws[kernel.K] = sc.steps
    spiked = replace(run, stats=workspace.stats(ws))
    assert isinstance(spiked, RunResult)
    assert summarize(spiked).first_envelope_exit == pytest.approx(k_spike * sc.timestep)
    assert summarize(spiked).max_theta_over_rho1 == pytest.approx(1.01)
    assert any(
        f"left the rho1 envelope at t = {k_spike * sc.timestep:.3f} s" in f
        for f in judge(spiked).failures
    )


def test_torque_is_held_for_the_control_period():
    from segway_mj.controllers import PPC

    calls = []

    class Counting(PPC):
        def __call__(self, t, *state):
            calls.append(t)
            return super().__call__(t, *state)

    sc = scenario.load("paper-fig2", ["control_period_s=0.01"])
    run = simulate(sc, controller=Counting(sc.controller.ppc))
    assert len(calls) == sc.steps // 10 and np.allclose(np.diff(calls), 0.01)
    assert np.allclose(np.diff(run.log["t"]), 0.01)
    assert judge(run).passed  # the paper's law still balances at 100 Hz


def test_callback_and_loop_hooks_give_the_same_run():
    sc = short("paper-fig7a", 16.5)
    a = simulate(sc, hook="callback")
    b = simulate(sc, hook="loop")
    for name in STATE_FIELDS:
        np.testing.assert_array_equal(a.log[name], b.log[name], err_msg=name)
    assert a.stats == b.stats and a.events == b.events


def test_the_same_scenario_gives_a_bit_identical_run():
    sc = short("paper-fig2", 3.0)
    a, b = simulate(sc), simulate(sc)
    for name in STATE_FIELDS:
        np.testing.assert_array_equal(a.log[name], b.log[name], err_msg=name)


@pytest.mark.parametrize("controller", ["ppc", "lqr"])
def test_mirrored_initial_tilts_give_mirrored_runs(controller):
    plus = simulate(scenario.load("paper-fig2", controller=controller))
    minus = simulate(scenario.load("paper-fig3", controller=controller))
    for name in (
        "theta",
        "theta_dot",
        "wheel_angle",
        "wheel_rate",
        "x",
        "v",
        "tau",
        "z1",
        "z2",
        "eps1",
        "eps2",
        "alpha",
        "mu",
        "eta",
    ):
        np.testing.assert_allclose(minus.log[name], -plus.log[name], atol=1e-9, err_msg=name)
    for name in ("b", "rho1", "rho2", "zeta", "nussbaum"):
        np.testing.assert_allclose(minus.log[name], plus.log[name], atol=1e-9, err_msg=name)


def test_paper_fig2_reproduces_the_independent_reproduction():
    """An independent reproduction of the equations found: peak ~27°, |θ| < 1° after ~3.7 s,
    peak |τ| ~345 N·m, ~5.5 m travelled, ζ ends near 2.6 with N(ζ) > 0."""
    run = simulate(scenario.load("paper-fig2"))
    s = summarize(run)
    assert math.degrees(s.max_abs_theta) == pytest.approx(27.0, abs=1.0)
    assert s.settle_time == pytest.approx(3.7, abs=0.2)
    assert s.peak_abs_tau == pytest.approx(345.0, rel=0.05)
    assert s.final_x == pytest.approx(5.5, rel=0.05)
    assert s.final_zeta == pytest.approx(2.6, abs=0.1) and run.log["nussbaum"][-1] > 0


def test_logged_b_and_rolling_follow_the_plant():
    from segway_mj.dynamics import b_coefficient

    sc = short("paper-fig5-rider", 3.0)
    run = simulate(sc)
    np.testing.assert_allclose(run.log["b"], b_coefficient(sc.plant, run.log["theta"]), rtol=1e-9)
    np.testing.assert_allclose(run.log["x"], sc.plant.r * run.log["wheel_angle"], atol=1e-6)
    np.testing.assert_allclose(run.log["v"], sc.plant.r * run.log["wheel_rate"], atol=1e-4)


def test_disturbance_is_logged_and_acts_only_in_its_window():
    sc = short("paper-fig7a", 17.0)
    run = simulate(sc)
    t, d = run.log["t"], run.log["disturbance"]
    inside = (t >= 15.0) & (t < 16.0)
    assert np.all(d[inside] == 200.0) and np.all(d[~inside] == 0.0)
    quiet = simulate(short("paper-fig7a", 17.0, "disturbance.0.torque_nm=0"))
    before = t < 15.0
    np.testing.assert_array_equal(run.log["theta"][before], quiet.log["theta"][before])
    assert np.max(np.abs(run.log["x"][~before] - quiet.log["x"][~before])) > 0.1


def test_force_disturbance_pushes_the_body():
    base = short("paper-fig6a", 6.0)
    pushed = replace(base, disturbances=(scenario.Disturbance("force", 4.0, 4.5, fx=100.0),))
    a, b = simulate(base), simulate(pushed)
    after = a.log["t"] >= 4.0
    assert np.max(np.abs(b.log["x"][after] - a.log["x"][after])) > 0.05
    expected = 100.0 * base.plant.l * np.cos(b.log["theta"])
    window = (b.log["t"] >= 4.0) & (b.log["t"] < 4.5)
    np.testing.assert_allclose(b.log["disturbance"][window], expected[window], rtol=1e-12)


def test_motor_limit_saturates_the_applied_torque():
    run = simulate(short("torque-limit", 0.3))
    assert np.max(np.abs(run.log["tau"])) <= 60.0
    assert np.max(np.abs(run.log["tau_cmd"])) > 60.0


def test_a_controller_exception_closes_sinks_with_status_error():
    closed = {}

    class Sink:
        def open(self, sc, meta):
            pass

        def write(self, block):
            closed.setdefault("rows", 0)
            closed["rows"] += len(block["t"])

        def close(self, status, events):
            closed["status"] = status

    class Boom:
        def reset(self, *, control_period):
            self.n = 0

        def __call__(self, t, *state):
            if t >= 1.5:
                raise ValueError("boom")
            return 0.0

    with pytest.raises(
        ControllerError, match=r"at t = 1\.500 s the controller raised ValueError: boom"
    ):
        simulate(
            short("paper-fig6a", 3.0, "initial.theta_deg=0"), controller=Boom(), sinks=[Sink()]
        )
    assert closed == {"rows": 1500, "status": "error"}


FEATHER = [
    "initial.theta_deg=0",
    "plant.m=1e-3",
    "plant.M=1e-3",
    "plant.l=1e-3",
    "plant.Ib=1e-6",
    "plant.Iw=1e-6",
]


@pytest.mark.parametrize(
    ("torque", "detail"),
    [
        # 1e9 rad/s²: past the loop's own bound, below MuJoCo's (it would not reset the data)
        (1e3, "an acceleration reached 9.99e+08 (bound 1e+08)"),
        # 1e12 rad/s²: past MuJoCo's mjMAXVAL too, which resets the data inside mj_step
        (1e6, "MuJoCo reset the state"),
    ],
)
def test_a_state_that_blows_up_ends_the_run_at_that_step_and_nothing_after_is_logged(
    torque: float, detail: str, tmp_path
):
    """A pitch pulse from t = 1 s on a feather of a Segway: the first step of the pulse
    accelerates the body past any physical value; the run stops at that step, named, and
    nothing after it is logged, whichever of the two checks sees it first."""
    sc = scenario.load("paper-fig2", ["duration_s=3", *FEATHER])
    text = sc.text + (
        f'\n[[disturbance]]\nkind = "pitch_torque"\nstart_s = 1.0\nend_s = 1.1\n'
        f"torque_nm = {torque!r}\n"
    )
    path = tmp_path / "paper-fig2.toml"
    path.write_text(text, encoding="utf-8")
    for hook in ("loop", "callback"):
        run = simulate(scenario.load(path, ["duration_s=3", *FEATHER]), hook=hook)
        assert run.status == "diverged"
        stop = run.stop_event
        assert stop is not None and stop.kind == "simulation_unstable", run.events
        assert detail in stop.detail
        assert 1.0 < stop.t <= 1.002, stop  # the step after the pulse began, not a second later
        assert run.log["t"][-1] < stop.t  # no row at or after the blow-up
        for name in STATE_FIELDS:
            assert np.all(np.isfinite(run.log[name])), name
        assert not judge(run).passed


@pytest.mark.parametrize("value", ["1e300", "-1e7", "1.000001e6"])
@pytest.mark.parametrize("key", ["torque_nm", "fx_n"])
def test_a_wrench_past_the_physical_bound_is_refused_at_load(key: str, value: str, tmp_path):
    """What MuJoCo does with a wrench near mjMAXVAL depends on its release (4.1 drops a
    1e300 N·m torque without a word): such a scenario never runs."""
    kind = "pitch_torque" if key == "torque_nm" else "force"
    path = tmp_path / "big.toml"
    path.write_text(
        f'name = "big"\nduration_s = 2.0\n\n[[disturbance]]\nkind = "{kind}"\n'
        f"start_s = 1.0\nend_s = 1.5\n{key} = {value}\n",
        encoding="utf-8",
    )
    with pytest.raises(scenario.ScenarioError) as err:
        scenario.load(path)
    assert str(err.value) == (
        f"{path}:8: disturbance.0.{key}: must be within ±1e+06 (a physical bound on a wrench), "
        f"got {float(value)!r}"
    )
    scenario.load(path, [f"disturbance.0.{key}=1e6"])  # the bound itself is allowed


def test_a_non_finite_torque_is_a_controller_error_with_the_log_finished(tmp_path):
    from segway_mj.controllers import PPC
    from segway_mj.logs.mcap.read import read_log
    from segway_mj.logs.mcap.sink import McapSink

    class NaNAt2(PPC):
        def __call__(self, t, *state):
            return math.nan if t >= 2.0 else super().__call__(t, *state)

    path = tmp_path / "nan.mcap"
    with pytest.raises(ControllerError, match=r"at t = 2\.000 s the controller returned nan"):
        simulate(short("paper-fig2", 4.0), controller=NaNAt2(), sinks=[McapSink(path)])
    cols, meta = read_log(path)
    assert meta["run"]["status"] == "error" and cols["t"][-1] < 2.0


def test_the_compiled_law_and_its_uncompiled_source_give_the_same_paper_fig2():
    """paper-fig2 with the PPC compiled (native loop, and MuJoCo's callback) and with the
    same source run by CPython (ppc_step.py_func, called from the Python path): every
    logged field and every statistic identical, bit for bit."""
    from segway_mj.controllers import PPC

    class Uncompiled(PPC):  # overrides __call__: the compiled law no longer stands for it
        def __call__(self, t, *state):
            return super().__call__(t, *state)

    sc = scenario.load("paper-fig2")
    ref = simulate(sc, controller=Uncompiled())
    assert ref.controller_name == "Uncompiled"
    for hook in ("loop", "callback"):
        run = simulate(sc, hook=hook)
        for name in STATE_FIELDS:
            np.testing.assert_array_equal(run.log[name], ref.log[name], err_msg=name)
        assert run.stats == ref.stats and run.events == ref.events


def test_runs_step_with_mujocos_profiling_clock_off_and_put_it_back():
    """The bindings install ``mjcb_time`` (MjData.timer's clock, a quarter of a step here):
    a run, a sweep's threads and an env step go without it, and it is back afterwards;
    the physics is the same either way."""
    import contextlib
    import threading

    import mujoco

    from segway_mj.batch import simulate_batch
    from segway_mj.pipeline import mjapi

    assert mjapi.timers_enabled()  # the bindings' default
    seen: list[bool] = []

    class Watch:
        def reset(self, *, control_period):
            pass

        def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):
            seen.append(mjapi.timers_enabled())
            return -60.0 * theta - 8.0 * theta_dot

    sc = scenario.load("paper-fig2", ["duration_s=0.05"])
    run = simulate(sc, controller=Watch())
    assert seen and not any(seen)
    assert mjapi.timers_enabled()
    # Nested and concurrent blocks: the clock comes back when the last one ends.
    inside, release = threading.Event(), threading.Event()

    def hold() -> None:
        with mjapi.timers_off():
            inside.set()
            release.wait(10)

    th = threading.Thread(target=hold)
    th.start()
    inside.wait(10)
    with mjapi.timers_off():
        assert not mjapi.timers_enabled()
    assert not mjapi.timers_enabled()  # the other thread's block still runs
    release.set()
    th.join()
    assert mjapi.timers_enabled()
    simulate_batch([sc, sc], nthread=2)
    assert mjapi.timers_enabled()
    # The clock is only read: with it on, a plant steps to the very same state.
    from segway_mj.plant import Plant

    states = []
    for off in (False, True):
        p = Plant(sc.plant, timestep=sc.timestep)
        p.reset(theta=sc.initial.theta)
        with mjapi.timers_off() if off else contextlib.nullcontext():
            mujoco.mj_step(p.model, p.data, nstep=200)
        states.append(np.concatenate([p.data.qpos, p.data.qvel]))
        assert (p.data.timer[0].duration > 0) != off  # timed only with the clock on
    assert np.array_equal(states[0], states[1])
    assert run.stats.steps == sc.steps
