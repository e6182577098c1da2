"""A sweep's scenarios made the fast way (the base read once, its gains tables read once per
content, run ids without the generic walk) equal those of ``scenario.load``, bit for bit."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import random
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from segway_mj import scenario
from segway_mj.batch import RunSummary
from segway_mj.logs.mcap.schema import json_text
from segway_mj.studies import sweep as sweep_mod


@pytest.fixture
def reference(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """``scenario.load`` and ``sweep.run_id`` as they were: every gains table read and
    checked again, the record walked by ``dataclasses.asdict``."""

    def load(path: Path, overrides: list[str], controller: str | None) -> Any:
        with monkeypatch.context() as m:
            m.setattr(scenario.controller, "_gains_table", scenario._read_gains)
            try:
                return scenario.load(path, overrides, controller=controller)
            except scenario.ScenarioError as exc:
                return str(exc)

    def run_id(sc: scenario.Scenario) -> str:
        with monkeypatch.context() as m:
            m.setattr(scenario.record, "_plain", dataclasses.asdict)
            d = sc.resolved()
        for key in ("name", "description", "tags", "source"):
            d.pop(key, None)
        return hashlib.sha256(json_text(d).encode()).hexdigest()[:16]

    yield load, run_id


def fast(path: Path, raw: dict[str, Any], text: str, overrides: list[str], ctrl: str | None) -> Any:
    try:
        return scenario.load_over(raw, str(path), text, overrides, controller=ctrl)
    except scenario.ScenarioError as exc:
        return str(exc)


@pytest.mark.parametrize("name", sorted(sweep_mod.known_sweeps()))
def test_every_run_of_a_shipped_sweep_equals_its_scenario_load(name: str, reference: Any) -> None:
    load, old_id = reference
    sweep = sweep_mod.load(sweep_mod.known_sweeps()[name])
    path = scenario.resolve_path(sweep.base)
    made = sweep_mod.scenarios(sweep)
    ids = sweep_mod.run_ids(sweep)
    assert len(made) == len(ids) == len(sweep.points)
    for point, sc, rid in zip(sweep.points, made, ids, strict=True):
        ref = load(path, sweep.overrides(point), sweep.controller)
        assert sc == ref
        assert rid == old_id(ref) == sweep_mod.run_id(ref)


# Keys a sweep may set, and values good and bad for them (types TOML tells apart, -0.0,
# out-of-range, non-finite, unknown keys, a table replaced by a number).
_KEYS = [
    "plant.m", "plant.l", "plant.tau_max", "plant.bogus", "plant", "duration_s", "timestep_s",
    "control_period_s", "initial.theta_deg", "initial.x_m", "initial.theta_dot_deg_s",
    "controller.ppc.zeta0", "controller.ppc.rho1_0", "controller.ppc.k1", "controller.ppc",
    "controller.lqr.q_theta", "controller.pid.kp", "controller.smc.k", "controller.mrac.gamma",
    "controller.design_plant.m", "controller.type", "controller.custom.a",
    "expect.max_abs_theta_deg", "expect.inside_rho1", "sensors.seed", "sensors.gyro.rate_hz",
    "sensors.gyro.bias_deg_s",
    "estimator.type", "motor.enabled", "motor.gear_ratio", "disturbance.0.torque_nm",
    "disturbance.0.start_s", "disturbance.1.end_s", "world.friction", "reference.kind", "tags",
    "name", "nope.key",
]  # fmt: skip
_VALUES = [
    "0.0", "-0.0", "1", "1.0", "true", "false", "-1.0", "2.5", "40.0", "120", "0.002", "0.005",
    "1e9", "nan", "inf", '"x"', "lqr", "pid", "ppc", "smc", "kalman", "[1, 2]", '["a"]', "{}",
    "0.3", "-5.0", "7",
]  # fmt: skip
_MALFORMED = ["noequals", "a..b=1", "=3", "disturbance.x.torque_nm=1"]


def _random_overrides(rng: random.Random) -> tuple[list[str], str | None]:
    out = [f"{rng.choice(_KEYS)}={rng.choice(_VALUES)}" for _ in range(rng.randint(0, 4))]
    if rng.random() < 0.05:
        out.insert(rng.randrange(len(out) + 1), rng.choice(_MALFORMED))
    ctrl = rng.choice([None, None, None, "ppc", "lqr", "pid", "bogus"])
    return out, ctrl


def test_random_overrides_give_the_scenarios_and_errors_of_scenario_load(reference: Any) -> None:
    load, old_id = reference
    rng = random.Random(20261215)
    made = errors = 0
    for path in scenario.known_scenarios().values():
        text, raw = scenario.read_toml(path)
        untouched = copy.deepcopy(raw)
        for _ in range(25):
            overrides, ctrl = _random_overrides(rng)
            got = fast(path, raw, text, overrides, ctrl)
            ref = load(path, overrides, ctrl)
            assert got == ref, (path.name, overrides, ctrl)
            if isinstance(got, scenario.Scenario):
                made += 1
                assert sweep_mod.run_id(got) == old_id(ref)
            else:
                errors += 1
                assert "\n" not in got
        assert raw == untouched  # the base is shared by every run: never changed
    assert made > 100 and errors > 100  # both paths were exercised


def test_a_gains_table_read_before_does_not_stand_for_one_that_only_compares_equal(
    reference: Any,
) -> None:
    """0.0 and -0.0 (and 1, 1.0, true) are equal in Python, not in a run's record or to the
    reader: the cache of gains tables keeps them apart."""
    load, old_id = reference
    path = scenario.resolve_path("paper-fig2")
    text, raw = scenario.read_toml(path)
    ids = []
    for value in ("0.0", "-0.0", "0.0", "1", "1.0", "true"):
        over = [f"controller.ppc.zeta0={value}"]
        got, ref = fast(path, raw, text, over, None), load(path, over, None)
        assert got == ref
        if isinstance(got, scenario.Scenario):
            ids.append(sweep_mod.run_id(got))
            assert ids[-1] == old_id(ref)
        else:
            assert "controller.ppc.zeta0" in got and "number" in got
    assert len(ids) == 5 and ids[0] == ids[2] != ids[1]  # -0.0 is its own run


def test_a_row_holds_the_summary_as_asdict_gives_it() -> None:
    s = RunSummary("completed", "", 1.0, True, 2.0, 3.0, 4.0, 5.0, 0.5, 0.1, 0.2, 0.3, False, 2,
                   {"iae": 1.5, "rms_tau": 2.5})  # fmt: skip
    got = sweep_mod._summary_fields(s)
    assert got == dataclasses.asdict(s) and list(got) == list(dataclasses.asdict(s))
    got["metrics"]["iae"] = 0.0  # a row's copy, not the summary's
    assert s.metrics["iae"] == 1.5


def test_a_table_set_by_one_run_is_not_another_runs() -> None:
    """``--set`` values read once are shared by the runs; a table is each run's own, since a
    later ``--set`` of the same run writes into it."""
    path = scenario.resolve_path("paper-fig2")
    text, raw = scenario.read_toml(path)
    first = scenario.load_over(raw, str(path), text, ["sensors={}", "sensors.seed=3"])
    second = scenario.load_over(raw, str(path), text, ["sensors={}"])
    assert first.sensors.seed == 3 and second.sensors.seed == 0
    assert second == scenario.load(path, ["sensors={}"])
