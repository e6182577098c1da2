"""The 3D world as scenario keys: ``plant.model = "3d"`` and ``[world]``, parsed and checked."""

from __future__ import annotations

import json
import math

import pytest

from segway_mj import scenario
from segway_mj.scenario import ScenarioError, World
from segway_mj.scenario.world import Heading, Patch, Push, RiderChange

WORLD3D = """\
name = "w3d"
duration_s = 2
[plant]
model = "3d"
[world]
friction = 2.0
[[world.patch]]
x_min_m = 1
x_max_m = 3
friction = 0.1
[world.slope]
angle_deg = 10
[[world.push]]
start_s = 0.5
end_s = 0.6
fy_n = 50
height_m = 0.8
[world.lean]
points_s_deg = [[0, 0], [1, 5]]
[[world.rider_change]]
t_s = 1.0
mass_kg = 0
[world.heading]
kp_nm_rad = 500
[[world.heading.turn]]
start_s = 0.2
end_s = 1.0
rate_deg_s = 30
"""


@pytest.fixture
def world_file(tmp_path):
    path = tmp_path / "w3d.toml"
    path.write_text(WORLD3D)
    return path


def test_world_keys_map_to_the_world_options_in_si_units(world_file):
    w = scenario.load(world_file).world
    assert w.is3d and w.options.friction == 2.0
    assert w.options.patches == (Patch(1.0, 3.0, 0.1),)
    assert w.options.slope is not None and w.options.slope.angle == pytest.approx(math.radians(10))
    assert w.options.pushes == (Push(0.5, 0.6, (0.0, 50.0, 0.0), height=0.8),)
    assert w.options.rider_changes == (RiderChange(1.0, 0.0),)
    assert w.options.lean is not None
    assert w.options.lean.points[1] == (1.0, pytest.approx(math.radians(5)))
    assert w.heading is not None and (w.heading.kp, w.heading.kd) == (500.0, Heading().kd)
    assert w.heading.turns == ((0.2, 1.0, pytest.approx(math.radians(30))),)


def test_a_3d_scenario_round_trips_through_its_resolved_record(world_file):
    sc = scenario.load(world_file)
    back = scenario.from_resolved(json.loads(json.dumps(sc.resolved())))
    assert back.world == sc.world


def test_the_planar_default_keeps_its_record():
    sc = scenario.load("paper-fig2")
    assert sc.world == World() and "world" not in sc.resolved()
    assert scenario.from_resolved(sc.resolved()).world == World()


@pytest.mark.parametrize(
    ("override", "key", "rule"),
    [
        ("world.friction=-1", "world.friction", "must be > 0"),
        ("world.patch.0.x_max_m=0", "world.patch.0.x_max_m", "must be > x_min"),
        ("world.slope.angle_deg=80", "world.slope.angle_deg", "must be nonzero and within"),
        ("world.push.0.start_s=5", "world.push.0.start_s", "must be < duration_s"),
        ("world.rider_change.0.mass_kg=-1", "world.rider_change.0.mass_kg", "must be >= 0"),
        ("world.heading.enabled=false", "world.heading.enabled", "is false"),
        ("world.lean.points_s_deg=[[0, 40]]", "world.lean.points_s_deg", "within ±0.5 rad"),
        ("world.bogus=1", "world.bogus", "unknown key"),
        ('plant.model="flat"', "plant.model", "must be one of planar, 3d"),
    ],
)
def test_a_bad_world_key_is_one_clear_error(world_file, override, key, rule):
    with pytest.raises(ScenarioError) as err:
        scenario.load(world_file, [override])
    assert err.value.key == key and rule in err.value.rule


def test_a_required_world_key_is_named(tmp_path):
    path = tmp_path / "w.toml"
    path.write_text('[plant]\nmodel = "3d"\n[[world.patch]]\nx_min_m = 1\n')
    with pytest.raises(ScenarioError) as err:
        scenario.load(path)
    assert err.value.key == "world.patch.0.x_max_m" and "is required" in err.value.rule
    assert err.value.line == 3


def test_world_on_the_planar_model_is_an_error():
    with pytest.raises(ScenarioError) as err:
        scenario.load("paper-fig2", ["world.friction=1"])
    assert err.value.key == "world" and 'plant.model = "3d" only' in err.value.rule
