"""The notebook API: scenarios with overrides, runs, sweeps and the league as tables."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import segway_mj
from segway_mj import api
from segway_mj.cli import main
from segway_mj.logs.mcap.read import read_log
from segway_mj.scenario import ScenarioError
from segway_mj.sim import STATE_FIELDS

ROOT = Path(__file__).resolve().parent.parent


def test_load_takes_dotted_keys_as_a_dict_or_keywords():
    a = api.load("paper-fig2", {"plant.m": 40.0, "duration_s": 2})
    b = segway_mj.load("paper-fig2", **{"plant.m": 40.0, "duration_s": 2})
    assert a.plant.m == b.plant.m == 40.0 and a.duration == b.duration == 2.0
    assert api.load("paper-fig2", {"plant.m": 40.0}, **{"plant.m": 50.0}).plant.m == 50.0


def test_load_refuses_a_bad_key_naming_it():
    with pytest.raises(ScenarioError, match=r"--set: plant\.m: "):
        api.load("paper-fig2", **{"plant.m": -1.0})
    with pytest.raises(ScenarioError, match="nope"):
        api.load("paper-fig2", nope=1)


def test_run_table_has_the_mcap_columns_and_values(tmp_path):
    sc = api.load("noisy-imu-fig2", duration_s=0.5)
    r = api.run(sc)
    assert isinstance(r.table, pd.DataFrame)
    log = tmp_path / "run.mcap"
    code = main(["run", "noisy-imu-fig2", "--set", "duration_s=0.5", "--mcap", str(log)])
    assert code == (0 if r.passed else 1)
    state, _ = read_log(log)
    assert list(r.table.columns[: len(STATE_FIELDS)]) == list(STATE_FIELDS)
    assert "est_theta" in r.table.columns  # the run's signals follow the state
    for name in state:
        assert np.array_equal(r.table[name].to_numpy(), state[name], equal_nan=True), name
    assert r.events[-1].kind == "verdict" and r.summary.duration == 0.5


def test_run_takes_a_law_name_or_an_object():
    sc = api.load("paper-fig2", duration_s=0.3)
    assert api.run(sc, "lqr").result.controller_name == "lqr"

    class Zero:
        def reset(self, *, control_period: float) -> None:
            pass

        def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):
            return 0.0

    fell = api.run(api.load("paper-fig2", duration_s=5), Zero())
    assert not fell.passed and fell.result.stop_event.kind == "fell"
    assert (fell.table["tau_cmd"] == 0.0).all()
    with pytest.raises(ScenarioError, match="no_such_module"):
        api.run(sc, "no_such_module:Law")


def test_the_notebook_runs_block_by_block(capsys):
    text = (ROOT / "docs" / "notebook.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 5
    namespace: dict[str, object] = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"docs/notebook.md block {i}", "exec"), namespace)
    tilts, rows = namespace["tilts"], namespace["rows"]
    assert isinstance(tilts, pd.DataFrame) and len(tilts) == 2
    assert sorted(tilts["initial.theta_deg"]) == [10.0, 30.0]
    assert isinstance(rows, pd.DataFrame) and len(rows) == 4
    assert set(rows["controller"]) == {"ppc", "lqr"}
