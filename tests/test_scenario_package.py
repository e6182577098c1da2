"""The scenario package stands on its own: importing it loads neither MuJoCo nor the model,
the stages or the run loop, and its payload rule measures the Segway as MuJoCo does."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest

from segway_mj.dynamics import PlantParams
from segway_mj.errors import ParameterError
from segway_mj.scenario.geometry import PLATFORM_TOP, box_distance, segway_shapes
from segway_mj.scenario.world import Lean, Payload, WorldOptions

ROOT = Path(__file__).resolve().parent.parent
ABOVE = ("segway_mj.world", "segway_mj.plant", "segway_mj.actuation", "segway_mj.native",
         "segway_mj.sim")  # fmt: skip


def test_importing_the_scenario_package_loads_nothing_above_it() -> None:
    code = "import json, sys\nimport segway_mj.scenario\nprint(json.dumps(sorted(sys.modules)))\n"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout
    loaded = json.loads(out)
    assert not [m for m in loaded if m == "mujoco" or m.startswith("mujoco.")]
    assert not [m for m in loaded if m in ABOVE or m.startswith(tuple(f"{a}." for a in ABOVE))]


def _cases(n: int) -> list[tuple[PlantParams, float, Payload]]:
    rng = random.Random(7)
    out = []
    for _ in range(n):
        p = PlantParams(l=rng.uniform(0.5, 1.4), r=rng.uniform(0.1, 0.4))
        if rng.random() < 0.4:
            p = PlantParams()
        lean = rng.uniform(-0.4, 0.4) if rng.random() < 0.5 else 0.0
        payload = Payload(
            10.0,
            half_size=rng.uniform(0.01, 0.35),
            x=rng.uniform(-0.5, 0.5),
            drop_height=rng.choice([0.0, rng.uniform(0.0, 0.9)]),
        )
        out.append((p, lean, payload))
    return out


def test_the_payload_rule_measures_each_part_as_mujoco_does(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Signed box-to-part distances against ``mj_geomDistance`` on the compiled 3D model:
    the same within MuJoCo's own convex-solver tolerance (the wheels' cylinders), so the
    rule (an overlap deeper than 1 µm) and its millimetres agree."""
    from segway_mj.world import model

    monkeypatch.setattr(model, "check_payload", lambda world, params: None)
    compared = 0
    for p, lean, payload in _cases(150):
        world = WorldOptions(payload=payload, lean=Lean(((0.0, lean),)))
        try:
            m = model.load_model3d(p, world)
        except (ParameterError, ValueError):
            continue  # a plant the 3D model does not take
        d = mujoco.MjData(m)
        hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rider_lean")
        d.qpos[m.jnt_qposadr[hinge]] = lean
        mujoco.mj_kinematics(m, d)
        box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "payload")
        centre = (payload.x, 0.0, p.r + PLATFORM_TOP + payload.drop_height + payload.half_size)
        half = (payload.half_size,) * 3
        for shape in segway_shapes(p, lean):
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, shape.name)
            theirs = mujoco.mj_geomDistance(m, d, box, g, 0.01, None)
            mine = min(box_distance(centre, half, shape), 0.01)
            assert mine == pytest.approx(theirs, abs=2e-6), (shape.name, p, lean, payload)
            compared += 1
    assert compared > 500


def test_the_parts_are_the_models_colliding_geoms_in_its_order() -> None:
    from segway_mj.world.model import load_model3d

    m = load_model3d(PlantParams())
    chassis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "chassis")
    names = [
        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        for g in range(m.ngeom)
        if m.geom_bodyid[g] >= chassis and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]
    assert names == [s.name for s in segway_shapes(PlantParams())]
