"""A user's own (``module:Class``) controller from the outside: a constructor or an import that
fails is one error line (exit 2), the design plant is handed to a law that asks for it (an
outside LQR scores what the built-in one does), and Ctrl-C to a sweep or a league whose
workers run Python controllers is reported once, by the parent, without a worker's
traceback."""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from reliability import (
    FINISH_S,
    assert_clean_stderr,
    children,
    cli_in_process,
    cli_process,
    kill_quietly,
    tally,
    wait_for,
)

from segway_mj import scenario as scenario_mod
from segway_mj.controllers import ControllerLoadError
from segway_mj.errors import ControllerError
from segway_mj.evaluate import judge, summarize
from segway_mj.sim import make_controller, simulate

OUTSIDE_LQR = "outside_lqr:LQR"

LAW = """
class Law:
    def __init__(self, name="ok"):
        {body}

    def reset(self, *, control_period):
        pass

    def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):
        return 1500.0 * theta + 400.0 * theta_dot + 30.0 * wheel_rate
"""

RAISES = {
    "KeyError": '{"ok": 1}[name]',
    "ValueError": 'raise ValueError(f"no law named {name}")',
    "ZeroDivisionError": "1 / 0",
    "OSError": 'open("/nonexistent/gains.json")',
    "Custom": "class Custom(Exception): pass\n        raise Custom(name)",
}


def _scenario_file(folder: Path, controller: str, custom: str = "") -> Path:
    path = folder / "mine.toml"
    path.write_text(
        f'name = "mine"\nduration_s = 0.5\n[initial]\ntheta_deg = 5.0\n'
        f'[controller]\ntype = "{controller}"\n{custom}',
        encoding="utf-8",
    )
    return path


@pytest.mark.parametrize("kind", sorted(RAISES))
@pytest.mark.parametrize("command", ["run", "check"])
def test_a_constructor_that_raises_is_one_error_line(
    kind: str, command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    law = tmp_path / f"law_{kind.lower()}.py"
    law.write_text(LAW.format(body=RAISES[kind]), encoding="utf-8")
    ref = f"{law}:Law"
    sc = _scenario_file(tmp_path, ref, '[controller.custom]\nname = "typo"\n')
    extra = ["--no-log"] if command == "run" else []
    code = cli_in_process([command, str(sc), *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert_clean_stderr(code, err)
    name = "FileNotFoundError" if kind == "OSError" else kind
    assert f"controller {ref!r}" in err and f"constructor raised {name}" in err, err
    tally("cases fuzzed")


IMPORTS = {
    "import-error": ("import segway_mj_no_such_module\n", "ModuleNotFoundError"),
    "syntax-error": ("class Law(:\n", "SyntaxError"),
    "attribute-error": ("import math\nmath.no_such_function()\n", "AttributeError"),
    "raises-at-import": ("raise RuntimeError('configure me first')\n", "RuntimeError"),
    "no-such-class": ("class Other:\n    pass\n", "has no class 'Law'"),
}


@pytest.mark.parametrize("case", sorted(IMPORTS))
@pytest.mark.parametrize("command", ["run", "check"])
def test_a_class_that_cannot_be_imported_is_one_error_line(
    case: str, command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source, says = IMPORTS[case]
    law = tmp_path / f"law_{case.replace('-', '_')}.py"
    law.write_text(source, encoding="utf-8")
    sc = _scenario_file(tmp_path, f"{law}:Law")
    extra = ["--no-log"] if command == "run" else []
    code = cli_in_process([command, str(sc), *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert_clean_stderr(code, err)
    assert says in err and law.name in err, err
    tally("cases fuzzed")


def test_a_constructor_that_raises_a_real_process(tmp_path: Path) -> None:
    """The same as a real command: exit 2, one line, no traceback."""
    (tmp_path / "ext.py").write_text(LAW.format(body=RAISES["KeyError"]), encoding="utf-8")
    sc = _scenario_file(tmp_path, "ext:Law", '[controller.custom]\nname = "typo"\n')
    proc = cli_process("run", sc, "--no-log", cwd=tmp_path)
    _, err = proc.communicate(timeout=FINISH_S)
    assert proc.returncode == 2, err
    assert_clean_stderr(proc.returncode, err)
    assert "controller 'ext:Law': its constructor raised KeyError: 'typo'" in err, err


def test_make_controller_raises_the_controller_error_a_league_row_is_made_of(
    tmp_path: Path,
) -> None:
    law = tmp_path / "law_bad.py"
    law.write_text(LAW.format(body=RAISES["ValueError"]), encoding="utf-8")
    sc = scenario_mod.load(
        str(_scenario_file(tmp_path, f"{law}:Law")), ["controller.custom.name=x"]
    )
    with pytest.raises(ControllerError) as caught:
        make_controller(sc)
    assert isinstance(caught.value, ControllerLoadError) and isinstance(caught.value, ValueError)
    assert "constructor raised ValueError: no law named x" in str(caught.value)
    with pytest.raises(ControllerError):  # simulate, as a league's row calls it
        simulate(sc, internals=False, keep_log=False)


# ---------------------------------------------------------------- the design plant


class _Plain:
    """A law of the first interface: ``reset(*, control_period)`` only."""

    def reset(self, *, control_period: float) -> None:
        self.period = control_period

    def __call__(
        self, t: float, theta: float, theta_dot: float, wheel_angle: float, wheel_rate: float
    ) -> float:
        return 1500.0 * theta + 400.0 * theta_dot + 30.0 * wheel_rate


class _Keywords(_Plain):
    def reset(self, **kwargs: Any) -> None:
        self.given = kwargs


def test_a_law_is_handed_the_design_plant_only_when_its_reset_takes_it() -> None:
    sc = scenario_mod.load("paper-fig6a", ["duration_s=0.2", "controller.design_plant.m=90"])
    plain, keywords = _Plain(), _Keywords()
    simulate(sc, controller=plain, internals=False, keep_log=False)
    simulate(sc, controller=keywords, internals=False, keep_log=False)
    assert plain.period == sc.control_period
    assert set(keywords.given) == {"control_period", "plant"}
    plant = keywords.given["plant"]
    assert plant.params == sc.controller.design_plant and plant.params.m == 90.0
    assert plant.params != sc.plant  # the design plant, not the simulated one
    assert (plant.timestep, plant.control_period) == (sc.timestep, sc.control_period)
    A, B = plant.linearization()
    assert A.shape == (4, 4) and B.shape == (4, 1)


PAPER_RUNS = ["paper-fig2", "paper-fig6a", "paper-fig7a"]
SETTLE_TOL_S = 0.005  # the two designs solve the same Riccati equation: the same gain to ~1e-12
PEAK_TOL = 1e-3  # relative


def _scored(name: str, controller: str, sets: list[str]) -> tuple[Any, Any, Any]:
    sc = scenario_mod.load(name, sets, controller=controller)
    run = simulate(sc, internals=False, keep_log=False)
    s = summarize(run)
    return run, s, judge(run, s)


@pytest.mark.parametrize(
    ("name", "sets"),
    [*((n, []) for n in PAPER_RUNS), ("paper-fig6a", ["controller.design_plant.m=100"])],
)
def test_an_outside_lqr_scores_what_the_built_in_lqr_scores(name: str, sets: list[str]) -> None:
    """Another project's LQR (tests/outside_lqr.py), designing itself on the design plant it
    is handed, against the built-in LQR on the paper suite's runs: the same balance and
    verdict, settle time within 5 ms, peak torque within 0.1 %. The last case designs both
    on a heavier rider than the one simulated: the outside law follows the design plant."""
    builtin, bs, bv = _scored(name, "lqr", sets)
    outside, os_, ov = _scored(name, OUTSIDE_LQR, sets)
    assert (outside.stop_event is None) == (builtin.stop_event is None)
    assert ov.passed == bv.passed, (ov.failures, bv.failures)
    if math.isinf(bs.settle_time):
        assert math.isinf(os_.settle_time)
    else:
        assert abs(os_.settle_time - bs.settle_time) <= SETTLE_TOL_S
    assert abs(os_.peak_abs_tau - bs.peak_abs_tau) <= PEAK_TOL * bs.peak_abs_tau
    assert abs(os_.max_abs_theta - bs.max_abs_theta) <= 1e-3 * bs.max_abs_theta


def test_the_outside_lqr_designs_on_the_design_plant_not_the_nominal_one() -> None:
    nominal = _scored("paper-fig6a", OUTSIDE_LQR, ["duration_s=3"])[1]
    heavier = _scored("paper-fig6a", OUTSIDE_LQR, ["duration_s=3", "controller.design_plant.m=100"])
    assert heavier[1].peak_abs_tau != nominal.peak_abs_tau


# ---------------------------------------------------------------- a stop signal


SLOW_LAW = """
import os
from pathlib import Path

class Law:
    def __init__(self):
        self.said = False

    def reset(self, *, control_period):
        pass

    def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):
        if not self.said:  # the worker is in its run: the test may signal now
            Path("started", f"{os.getpid()}").touch()
            self.said = True
        return 1500.0 * theta + 400.0 * theta_dot + 30.0 * wheel_rate
"""

SWEEP = """name = "slow"
base = "paper-fig2"
controller = "slow_law:Law"
set = ["duration_s=600"]
chunk = 1

[grid]
"plant.m" = [40.0, 60.0, 80.0, 120.0]
"""


def _interrupt_when_running(proc: Any, work: Path, sig: int) -> tuple[str, str]:
    """Once both workers are in a run of the Python law: ``sig`` to the process group."""
    started = work / "started"
    try:
        wait_for(lambda: len(list(started.iterdir())) >= 2, "the workers never ran", proc)
        os.killpg(proc.pid, sig)
        tally("signals sent")
        out, err = proc.communicate(timeout=FINISH_S)
    finally:
        kill_quietly(proc)
    return out, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_to_a_sweep_of_a_python_law_is_reported_once(
    sig: int, tmp_path: Path
) -> None:
    """Ctrl-C (SIGINT to the process group) or SIGTERM to it, while both pool workers run
    the Python law: the parent alone reports, no worker's traceback; the workers are gone,
    and no run is recorded as an error of a worker the signal ended."""
    (tmp_path / "slow_law.py").write_text(SLOW_LAW, encoding="utf-8")
    (tmp_path / "slow.toml").write_text(SWEEP, encoding="utf-8")
    (tmp_path / "started").mkdir()
    out_file = tmp_path / "out" / "slow.parquet"
    proc = cli_process(
        "sweep", "slow.toml", "-o", out_file, "--workers", "2", cwd=tmp_path,
        start_new_session=True,
    )  # fmt: skip
    _, err = _interrupt_when_running(proc, tmp_path, sig)
    assert "Traceback" not in err and "race condition" not in err, err
    name = signal.Signals(sig).name
    assert f"segway-mj: interrupted ({name}); the finished runs are kept" in err, err
    assert proc.returncode == 128 + sig, err
    assert children(proc.pid) == []
    if out_file.exists():
        from segway_mj.studies.sweep import read_results

        rows, _ = read_results(out_file)
        assert all(r["status"] != "error" for r in rows), rows


def test_ctrl_c_to_a_league_of_a_python_law_is_reported_once(tmp_path: Path) -> None:
    """The league's pool (a process per worker for a Python law) inherits the command's
    handlers: its workers leave Ctrl-C to the parent too."""
    (tmp_path / "slow_law.py").write_text(SLOW_LAW, encoding="utf-8")
    (tmp_path / "started").mkdir()
    suite = tmp_path / "slow-suite.toml"
    suite.write_text(
        'description = "long runs"\n'
        + "".join(
            f'[[run]]\nscenario = "paper-fig2"\nlabel = "m{m}"\n'
            f'set = ["duration_s=600", "plant.m={m}"]\n'
            for m in (40, 60, 80, 120)
        ),
        encoding="utf-8",
    )
    proc = cli_process(
        "league", "--suite", suite, "--controllers", "slow_law:Law", "-o", "out",
        "--workers", "2", cwd=tmp_path, start_new_session=True,
    )  # fmt: skip
    _, err = _interrupt_when_running(proc, tmp_path, signal.SIGINT)
    assert "Traceback" not in err and "race condition" not in err, err
    assert "interrupted (SIGINT)" in err, err
    assert proc.returncode == 130, err


class _CompiledPD(_Plain):
    """The same PD law, compiled: the native path the Python ones must match bit for bit."""

    def compiled(self) -> Any:
        from segway_mj.controllers import CompiledLaw

        return CompiledLaw(step=_pd_step(), params=np.array([1500.0, 400.0, 30.0]))


def _pd_step() -> Any:
    from numba import njit

    @njit
    def pd_step(t: float, s: Any, mem: Any, p: Any, out: Any) -> float:
        return 1500.0 * s[0] + 400.0 * s[1] + 30.0 * s[3]

    return pd_step


@pytest.mark.parametrize("name", ["paper-fig7a", "sensor-latency"])
def test_a_python_law_gives_the_compiled_run_on_every_hook(name: str) -> None:
    """The loop hook's one-call-per-step path, the callback hook's and the compiled law: the
    same state and torque at every logged step, the same statistics and events."""
    from segway_mj.sim import STATE_FIELDS

    sc = scenario_mod.load(name, ["duration_s=16"])
    native = simulate(sc, controller=_CompiledPD())
    for hook in ("loop", "callback"):
        run = simulate(sc, controller=_Plain(), hook=hook)
        for field in STATE_FIELDS:
            assert np.array_equal(run.log[field], native.log[field], equal_nan=True), (hook, field)
        assert run.stats == native.stats and run.events == native.events, hook
