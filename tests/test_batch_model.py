"""The sweep's edited models: the physics of a compiled model of the same plant, bit for bit."""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from segway_mj.dynamics import PlantParams
from segway_mj.plant import load_model, thread_model
from segway_mj.scenario import MotorParams

# What the compiler sets and mj_setConst does not: the viewer's scale and the free camera.
VISUAL_ONLY = {"stat.center", "stat.extent", "stat.meansize"}


def random_plants(seed: int, n: int) -> list[tuple[PlantParams, bool, MotorParams | None]]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        p = PlantParams(
            m=rng.uniform(30, 150),
            M=rng.uniform(2, 30),
            l=rng.uniform(0.3, 1.5),
            r=rng.uniform(0.1, 0.5),
            Iw=rng.uniform(0.05, 1.0),
            Ib=rng.uniform(1.0, 40.0),  # below and above the base's 5 kg·m² about z
            g=rng.uniform(9.0, 10.0),
            tau_max=[np.inf, 150.0][k % 2],
        )
        out.append((p, k % 4 == 0, MotorParams(enabled=True) if k % 3 == 0 else None))
    return out


def differences(a: object, b: object, prefix: str = "") -> set[str]:
    out = set()
    for name in dir(a):
        if name.startswith("_"):
            continue
        try:
            va, vb = getattr(a, name), getattr(b, name)
        except Exception:
            continue
        if isinstance(va, np.ndarray):
            if va.shape != vb.shape or not np.array_equal(va, vb, equal_nan=True):
                out.add(prefix + name)
        elif isinstance(va, (int, float)) and va != vb and not (va != va and vb != vb):
            out.add(prefix + name)
    return out


def test_an_edited_model_equals_the_compiled_one_but_for_the_viewers_statistics() -> None:
    seen: set[str] = set()
    for p, sensors, motor in random_plants(3, 24):
        a = thread_model(p, 0.001, sensors, motor)
        b = load_model(p, timestep=0.001, sensors=sensors, motor=motor)
        seen |= differences(a, b) | differences(a.opt, b.opt, "opt.")
        seen |= differences(a.stat, b.stat, "stat.") | differences(a.vis, b.vis, "vis.")
    assert seen <= VISUAL_ONLY, seen - VISUAL_ONLY
    assert seen, "the comparison compares nothing"  # the plants differ from the base's


def trajectory(m: mujoco.MjModel, steps: int, theta0: float) -> np.ndarray:
    """A closed loop (a PD law on the tilt) from ``theta0``: every step's full state."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    r = float(-m.wrap_prm[int(m.tendon_adr[0]) + 1])
    d.qpos[:] = [0.0, theta0, -theta0]
    d.qvel[:] = [0.3, 0.0, 0.3 / r]
    mujoco.mj_forward(m, d)
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    out = np.zeros((steps, size + m.nv))
    for k in range(steps):
        d.ctrl[0] = 900.0 * d.qpos[1] + 150.0 * d.qvel[1] + 5.0 * d.qvel[2]
        mujoco.mj_step(m, d)
        mujoco.mj_getState(m, d, out[k, :size], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        out[k, size:] = d.qacc
    return out


def test_an_edited_model_steps_bit_identical_trajectories_in_any_order() -> None:
    """Over random plants (torque limit on and off, the DC motor, sensors), each visited
    twice in a shuffled order by one thread's model: the same trajectory as the spec compile
    of that plant, every state bit for bit, for 600 steps of a closed loop."""
    plants = random_plants(11, 12)
    order = list(range(len(plants))) * 2
    np.random.default_rng(5).shuffle(order)
    compiled = {}
    for i in order:
        p, sensors, motor = plants[i]
        if i not in compiled:
            compiled[i] = trajectory(load_model(p, timestep=0.001, sensors=sensors, motor=motor),
                                     600, 0.2)  # fmt: skip
        edited = trajectory(thread_model(p, 0.001, sensors, motor), 600, 0.2)
        assert np.array_equal(edited, compiled[i]), (i, p)
    finals = {round(float(t[-1, 1]), 9) for t in compiled.values()}
    assert len(finals) == len(plants)  # the plants did move differently


def test_each_thread_has_its_own_model() -> None:
    p = PlantParams(m=70.0)
    mine = thread_model(p, 0.001)
    other: list[mujoco.MjModel] = []
    t = threading.Thread(target=lambda: other.append(thread_model(PlantParams(m=90.0), 0.001)))
    t.start()
    t.join()
    assert other[0] is not mine
    assert mine.body_mass[1] == 70.0 and other[0].body_mass[1] == 90.0
    assert thread_model(p, 0.001) is mine  # the same plant again: no edit, the same model
