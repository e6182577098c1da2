"""A payload whose box intersects the Segway where it is held is refused before any run."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from segway_mj import scenario
from segway_mj.cli import main
from segway_mj.errors import ParameterError
from segway_mj.scenario.world import Lean, Payload, WorldOptions
from segway_mj.world.model import load_model3d

ROOT = Path(__file__).resolve().parent.parent

BASE = """\
name = "payload"
duration_s = 1.0
[plant]
model = "3d"
"""


def _file(tmp_path: Path, table: str, extra: str = "") -> Path:
    path = tmp_path / "payload.toml"
    path.write_text(f"{BASE}{extra}[world.payload]\nmass_kg = 10.0\n{table}")
    return path


def test_a_box_in_the_riders_legs_is_one_line_naming_file_line_key_and_rule(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _file(tmp_path, "x_m = 0.0\ndrop_height_m = 0.1\n")
    assert main(["run", str(path), "--no-log"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"segway-mj: error: {path}:7: world.payload.x_m: must be clear of ")
    # The legs are capsules of radius 6 cm at y = ±0.1 m; the box reaches |y| = 8 cm.
    assert "overlaps rider_leg_left by 40 mm" in err


def test_the_refusal_is_exit_code_2_of_the_real_process(tmp_path: Path) -> None:
    path = _file(tmp_path, "half_size_m = 0.3\n")  # a crate as big as the platform
    proc = subprocess.run(
        [sys.executable, "-m", "segway_mj.cli", "check", str(path)],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1
    assert f"{path}:7: world.payload.half_size_m: must be clear of the rider" in proc.stderr


def test_a_set_that_moves_the_box_into_the_rider_is_named_as_the_set(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _file(tmp_path, "")
    assert main(["run", str(path), "--no-log", "--set", "world.payload.x_m=0.02"]) == 2
    assert "--set: world.payload.x_m: must be clear of" in capsys.readouterr().err


def test_the_default_place_and_a_box_resting_on_the_platform_are_accepted(
    tmp_path: Path,
) -> None:
    assert scenario.load(_file(tmp_path, "")).world.options.payload == Payload(10.0)
    # Touching the platform is not overlapping it.
    on = scenario.load(_file(tmp_path, "drop_height_m = 0.0\n")).world.options.payload
    assert on is not None and on.drop_height == 0.0


def test_the_riders_lean_at_the_drop_time_counts(tmp_path: Path) -> None:
    # Leaning back 6°, the legs sweep 0.36 m up by 3.8 cm: into the box 2 cm behind them.
    lean = "[world.lean]\npoints_s_deg = [[0, 0], [0.5, -6]]\n"
    with pytest.raises(scenario.ScenarioError, match="overlaps rider_leg"):
        scenario.load(_file(tmp_path, "drop_time_s = 0.5\n", lean))
    # Dropped before the lean, it is clear.
    scenario.load(_file(tmp_path, "drop_time_s = 0.0\n", lean))


def test_the_world_builder_itself_refuses_it() -> None:
    with pytest.raises(ParameterError, match="must be clear of") as info:
        load_model3d(world=WorldOptions(payload=Payload(5.0, x=0.0)))
    assert info.value.key == "payload"
    world = WorldOptions(
        payload=Payload(5.0, drop_time=0.5), lean=Lean(((0.0, 0.0), (0.5, math.radians(-6))))
    )
    with pytest.raises(ParameterError, match="overlaps rider_leg"):
        load_model3d(world=world)
