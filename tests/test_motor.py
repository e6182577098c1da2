"""The wheel motors: MuJoCo's dcmotor behind the drive gives what the parameters say, and no more.

The motor alone on a free wheel (no Segway) is measured against its parameters: stall torque,
no-load speed, the torque–speed line, friction and the winding's lag. The drive's own account
of each step (what it logs) is held to MuJoCo's ``actuator_force``.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from engine import stored

from segway_mj import scenario
from segway_mj.actuation import motor as am
from segway_mj.cli import main
from segway_mj.controllers import PPC
from segway_mj.native import kernel as kn
from segway_mj.native import workspace
from segway_mj.plant import Plant, build_motor
from segway_mj.scenario import MotorParams, ScenarioError
from segway_mj.sim import simulate

# A rotor on a hinge: the motor's only load is this inertia (and what the test adds).
FREE_WHEEL = """<mujoco>
  <option timestep="0.001" integrator="Euler"/>
  <worldbody>
    <body name="rotor">
      <joint name="wheel" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 0" mass="1" diaginertia="{inertia} {inertia} {inertia}"/>
    </body>
  </worldbody>
  <actuator><motor name="wheel_motor" joint="wheel"/></actuator>
</mujoco>"""

NOMINAL = MotorParams(enabled=True)
FRICTIONLESS = dataclasses.replace(NOMINAL, coulomb=0.0, viscous=0.0)
UNLIMITED = dataclasses.replace(FRICTIONLESS, current_limit=1e5)


class FreeWheel:
    """The motor alone, on a free rotor, driven through :func:`segway_mj.actuation.drive`."""

    def __init__(self, motor: MotorParams, *, inertia: float = 0.05) -> None:
        spec = mujoco.MjSpec.from_string(FREE_WHEEL.format(inertia=inertia))
        build_motor(spec, motor)
        self.m = spec.compile()
        self.d = mujoco.MjData(self.m)
        self.par = am.params(motor, self.m.opt.timestep)
        self.out = np.zeros(len(am.SIGNALS))
        self.gear = float(self.m.actuator_gear[0, 0])

    def step(self, tau_cmd: float) -> float:
        """One physics step at command ``tau_cmd``; returns |logged − MuJoCo's| torque."""
        m, d = self.m, self.d
        current = float(d.act[0]) if m.na else 0.0
        d.ctrl[0] = am.drive(self.par, tau_cmd, float(d.qvel[0]), current, self.out)
        mujoco.mj_step(m, d)
        return abs(self.out[am.TAU] - self.gear * float(d.actuator_force[0]))

    def torque_at(self, omega: float, tau_cmd: float) -> float:
        """The wheel torque MuJoCo's actuator gives at wheel speed ``omega`` (no step taken)."""
        m, d = self.m, self.d
        d.qvel[0] = omega
        d.ctrl[0] = am.drive(self.par, tau_cmd, omega, 0.0, self.out)
        mujoco.mj_forward(m, d)
        return float(d.qfrc_actuator[0])


def stall_torque(motor: MotorParams) -> float:
    """What the parameters say: the wheel torque of every motor at stall, full supply."""
    return motor.motors * motor.efficiency * motor.gear * motor.k * motor.supply / motor.resistance


def no_load_speed(motor: MotorParams) -> float:
    """The wheel speed at which the back-EMF equals the supply, rad/s."""
    return motor.supply / (motor.k * motor.gear)


def available(motor: MotorParams, omega: np.ndarray | float) -> np.ndarray:
    """The most wheel torque the motors can give at ``omega`` (the positive bound): the
    supply's line, cut by the current limit."""
    line = stall_torque(motor) * (1.0 - np.asarray(omega) / no_load_speed(motor))
    cap = motor.motors * motor.efficiency * motor.gear * motor.k * motor.current_limit
    return np.minimum(line, cap)


def test_stall_torque_matches_the_parameters() -> None:
    wheel = FreeWheel(UNLIMITED)
    measured = wheel.torque_at(0.0, 2.0 * stall_torque(UNLIMITED))
    assert measured == pytest.approx(stall_torque(UNLIMITED), rel=1e-12)
    assert wheel.out[am.VOLTAGE_LIMITED] == 1.0 and wheel.out[am.CURRENT_LIMITED] == 0.0


def test_no_load_speed_matches_the_parameters() -> None:
    wheel = FreeWheel(FRICTIONLESS)
    for _ in range(5000):  # mechanical time constant about 0.2 s here
        wheel.step(1e9)
    assert float(wheel.d.qvel[0]) == pytest.approx(no_load_speed(FRICTIONLESS), rel=1e-9)
    assert abs(wheel.out[am.TAU]) < 1e-9 and wheel.out[am.VOLTAGE] == FRICTIONLESS.supply


@pytest.mark.parametrize("efficiency", [1.0, 0.9, 0.5])
def test_the_torque_speed_line_matches_the_parameters(efficiency: float) -> None:
    motor = dataclasses.replace(FRICTIONLESS, efficiency=efficiency)
    wheel = FreeWheel(motor)
    w0 = no_load_speed(motor)
    omegas = np.linspace(-0.5 * w0, 1.5 * w0, 41)
    full = np.array([wheel.torque_at(w, 1e9) for w in omegas])
    # Past the no-load speed the supply brakes the wheel (down to the current limit).
    expected = np.clip(available(motor, omegas), -available(motor, 0.0), None)
    np.testing.assert_allclose(full, expected, rtol=1e-12, atol=1e-9)
    # Below both limits the commanded torque is what the wheel gets, at any speed.
    for w in omegas[(omegas > -0.4 * w0) & (omegas < 0.4 * w0)]:
        assert wheel.torque_at(float(w), 50.0) == pytest.approx(50.0, rel=1e-12)
        assert wheel.torque_at(float(w), -50.0) == pytest.approx(-50.0, rel=1e-12)


def test_the_current_limit_caps_the_torque_at_any_speed() -> None:
    wheel = FreeWheel(FRICTIONLESS)
    cap = available(FRICTIONLESS, -1e9)  # the current limit's share alone
    for w in (-5.0, 0.0, 2.0):  # below the speed where the supply's line meets the cap
        assert wheel.torque_at(w, 1e9) == pytest.approx(float(cap), rel=1e-12)
        assert wheel.out[am.CURRENT_LIMITED] == 1.0
        assert wheel.out[am.CURRENT] == pytest.approx(
            FRICTIONLESS.motors * FRICTIONLESS.current_limit, rel=1e-12
        )


def test_friction_slows_the_free_wheel_to_where_the_torque_line_meets_it() -> None:
    motor = dataclasses.replace(NOMINAL, coulomb=0.5, viscous=2e-3)
    wheel = FreeWheel(motor)
    for _ in range(5000):
        wheel.step(1e9)
    n, ratio = motor.motors, motor.gear
    coulomb, viscous = n * ratio * motor.coulomb, n * ratio**2 * motor.viscous
    slope = stall_torque(motor) / no_load_speed(motor)  # N·m per rad/s of the supply's line
    expected = (stall_torque(motor) - coulomb) / (slope + viscous)
    assert float(wheel.d.qvel[0]) == pytest.approx(expected, rel=1e-6)
    assert expected < 0.95 * no_load_speed(motor)  # friction made a difference


def test_dry_friction_holds_a_wheel_against_a_smaller_torque() -> None:
    motor = dataclasses.replace(NOMINAL, coulomb=0.5)
    wheel = FreeWheel(motor)
    breakaway = motor.motors * motor.gear * motor.coulomb
    for _ in range(500):
        wheel.step(0.9 * breakaway)
    assert abs(float(wheel.d.qvel[0])) < 1e-4
    for _ in range(500):
        wheel.step(1.2 * breakaway)
    assert float(wheel.d.qvel[0]) > 0.5


def test_the_winding_lags_by_its_time_constant() -> None:
    motor = dataclasses.replace(FRICTIONLESS, inductance=2e-3)
    # A rotor that hardly moves: the current alone responds (no back-EMF to speak of).
    wheel = FreeWheel(motor, inertia=1e6)
    tau_e = motor.inductance / motor.resistance  # the same for the motors in parallel
    steps = round(tau_e / wheel.m.opt.timestep)
    worst = max(wheel.step(100.0) for _ in range(steps))
    lagged = 1 - math.exp(-steps * wheel.m.opt.timestep / tau_e)
    assert wheel.out[am.TAU] == pytest.approx(100.0 * lagged, rel=1e-3)
    assert worst < 1e-9
    for _ in range(10 * steps):
        wheel.step(100.0)
    assert wheel.out[am.TAU] == pytest.approx(100.0, rel=1e-4)


@pytest.mark.parametrize(
    "motor",
    [
        NOMINAL,
        dataclasses.replace(NOMINAL, inductance=1e-3, efficiency=0.7),
        dataclasses.replace(NOMINAL, supply=12.0, current_limit=20.0, motors=1),
    ],
    ids=["nominal", "inductance", "weak"],
)
def test_what_the_drive_logs_is_what_mujoco_applies(motor: MotorParams) -> None:
    """Every step of a command that swings through both limits: the logged torque equals
    MuJoCo's ``actuator_force`` times the gear, and never exceeds what the motor can give
    at the step's speed."""
    wheel = FreeWheel(motor)
    worst = 0.0
    for k in range(4000):
        tau = 400.0 * math.sin(2 * math.pi * k / 2000)
        omega = float(wheel.d.qvel[0])
        worst = max(worst, wheel.step(tau))
        applied = wheel.out[am.TAU]
        if motor.inductance == 0:
            assert applied <= available(motor, omega) + 1e-9
            assert -applied <= available(motor, -omega) + 1e-9
    assert worst < 1e-9


def test_the_equivalent_motor_of_a_pair_is_two_motors() -> None:
    one = dataclasses.replace(FRICTIONLESS, motors=1)
    two = dataclasses.replace(FRICTIONLESS, motors=2)
    w1, w2 = FreeWheel(one), FreeWheel(two)
    for w in (0.0, 5.0, 15.0):
        assert w2.torque_at(w, 1e9) == pytest.approx(2 * w1.torque_at(w, 1e9), rel=1e-12)
        assert w2.out[am.CURRENT] == pytest.approx(2 * w1.out[am.CURRENT], rel=1e-12)


def test_the_segway_gets_a_dcmotor_only_when_enabled() -> None:
    ideal = Plant().model
    off = Plant(motor=MotorParams()).model
    assert off is ideal  # one compiled model: the disabled motor changes nothing
    on = Plant(motor=NOMINAL).model
    assert int(ideal.actuator_gaintype[0]) == int(mujoco.mjtGain.mjGAIN_FIXED)
    assert int(on.actuator_gaintype[0]) == int(mujoco.mjtGain.mjGAIN_DCMOTOR)
    assert float(on.actuator_gear[0, 0]) == pytest.approx(NOMINAL.efficiency * NOMINAL.gear)
    assert float(on.actuator_forcerange[0, 1]) == pytest.approx(
        NOMINAL.k * NOMINAL.motors * NOMINAL.current_limit
    )


def test_motor_keys_are_read_with_units_and_checked() -> None:
    sc = scenario.load(
        "paper-fig2",
        ["motor.enabled=true", "motor.supply_v=24", "motor.inductance_h=1e-4", "motor.motors=1"],
    )
    assert sc.motor.enabled and sc.motor.supply == 24.0 and sc.motor.motors == 1
    assert sc.resolved()["motor"]["inductance"] == 1e-4
    assert scenario.from_resolved(sc.resolved()).motor == sc.motor
    # Off, the motor is not part of the record: logs and run hashes stay as they were.
    assert "motor" not in scenario.load("paper-fig2").resolved()


@pytest.mark.parametrize(
    ("assignment", "key", "rule"),
    [
        ("motor.enabled=1", "motor.enabled", "must be true or false"),
        ("motor.motors=2.5", "motor.motors", "must be an integer in [1, 16], got 2.5"),
        ("motor.efficiency=1.2", "motor.efficiency", "must be in [0.01, 1], got 1.2"),
        ("motor.supply_v=0", "motor.supply_v", "must be in [0.01, 10000] V, got 0.0"),
        ("motor.k_nm_a=nan", "motor.k_nm_a", "must be finite"),
        ("motor.speed=3", "motor.speed", "unknown key (known: coulomb_nm"),
    ],
)
def test_bad_motor_input_names_the_key_and_the_rule(assignment: str, key: str, rule: str) -> None:
    with pytest.raises(ScenarioError) as err:
        scenario.load("paper-fig2", [assignment])
    assert err.value.source == "--set" and err.value.key == key and rule in err.value.rule


def test_an_ideal_torque_limit_on_top_of_the_motor_is_refused() -> None:
    with pytest.raises(ScenarioError) as err:
        scenario.load("torque-limit", ["motor.enabled=true"])
    assert err.value.key == "plant.tau_max" and "motor.enabled" in err.value.rule


# ---------------------------------------------------------------- the motors in the closed loop

# paper-fig2 (3 s) before motors existed: (θ, τ) at steps 0, 250, 1000, 2999, and peak |τ|,
# per engine (tests/engine.py; the PPC's on 4.0.1 from before, the rest recorded when the
# range was widened to 4.1: the same code).
BEFORE = {
    "mujoco 4.0.1 scipy 1.17.1": {
        "ppc": (
            [
                (0.3490658503988659, 0.0),
                (0.4784112633416237, 306.68621581690684),
                (-0.11649481004576492, -27.959922461318822),
                (-0.02244361062107946, -3.704898284881596),
            ],
            347.9547426537793,
        ),
        "lqr": (
            [
                (0.3490658503988659, 576.6172037072729),
                (-0.011035442801421427, -49.69215042602326),
                (-0.05588162868303817, -9.136832829319697),
                (0.008444684780919332, 1.5271902009744451),
            ],
            576.6172037072729,
        ),
    },
    "mujoco 4.1.0 scipy 1.17.1": {
        "ppc": (
            [
                (0.3490658503988659, 0.0),
                (0.4784112633416238, 306.6862158169073),
                (-0.11649481004576479, -27.959922461316786),
                (-0.022443610621079507, -3.704898284897744),
            ],
            347.9547426537793,
        ),
        "lqr": (
            [
                (0.3490658503988659, 576.6172037122141),
                (-0.011035442804955404, -49.69215042725784),
                (-0.05588162868328187, -9.13683282931682),
                (0.008444684781908199, 1.5271902011432772),
            ],
            576.6172037122141,
        ),
    },
}


@pytest.mark.parametrize("controller", ["ppc", "lqr"])
@pytest.mark.parametrize("hook", ["loop", "callback"])
def test_with_the_motor_off_a_run_is_what_it_was(controller: str, hook: str) -> None:
    plain = simulate(
        scenario.load("paper-fig2", ["duration_s=3"], controller=controller), hook=hook
    )
    off = ["duration_s=3", "motor.enabled=false"]
    keyed = simulate(scenario.load("paper-fig2", off, controller=controller), hook=hook)
    assert set(keyed.log) == set(plain.log)  # no motor signals either
    for field in plain.log:
        assert keyed.log[field].tobytes() == plain.log[field].tobytes(), field
    rows, peak = stored(BEFORE)[controller]
    for k, (theta, tau) in zip((0, 250, 1000, 2999), rows, strict=True):
        assert plain.log["theta"][k] == pytest.approx(theta, rel=1e-12, abs=1e-15)
        assert plain.log["tau"][k] == pytest.approx(tau, rel=1e-12, abs=1e-12)
    assert plain.stats.peak_abs_tau == pytest.approx(peak, rel=1e-12)


def test_with_the_motor_off_the_mcap_log_is_byte_for_byte_the_same(tmp_path: Path) -> None:
    plain, keyed = tmp_path / "plain.mcap", tmp_path / "keyed.mcap"
    base = ["run", "paper-fig2", "--set", "duration_s=2"]  # too short to settle: exit 1
    assert main([*base, "--mcap", str(plain)]) == 1
    off = ["--set", "motor.enabled=false"]
    assert main([*base, *off, "--mcap", str(keyed)]) == 1
    assert keyed.read_bytes() == plain.read_bytes()


def _omega(log: dict[str, np.ndarray]) -> np.ndarray:
    """The wheel's speed relative to the body (what the motors turn at, over the gear)."""
    return log["wheel_rate"] - log["theta_dot"]


@pytest.mark.parametrize("name", ["motor-limits-fig2", "battery-sag"])
def test_the_applied_torque_never_exceeds_what_the_motors_can_give(name: str) -> None:
    sc = scenario.load(name)
    run = simulate(sc)
    log, motor = run.log, sc.motor
    omega = _omega(log)
    tau = log["tau"]
    np.testing.assert_array_equal(tau, log["motor_tau"])  # tau is the applied torque
    np.testing.assert_array_equal(log["tau_cmd"], log["motor_tau_cmd"])
    assert np.all(tau <= available(motor, omega) + 1e-9)
    assert np.all(-tau <= available(motor, -omega) + 1e-9)
    # The limits really bit: the command asked for more than it got, and a flag says when.
    limited = (log["motor_voltage_limited"] == 1.0) | (log["motor_current_limited"] == 1.0)
    assert limited.any() and np.all(np.isin(log["motor_voltage_limited"], (0.0, 1.0)))
    gap = np.abs(log["tau_cmd"] - tau)
    assert gap[~limited].max() < 1e-9 and gap[limited].max() > 10.0
    assert run.stats.peak_abs_tau == pytest.approx(np.abs(tau).max(), rel=1e-15)
    # The electrical side adds up: v = R i + K N omega per equivalent motor, P = v i.
    e = am.equivalent(motor)
    v = e.resistance * log["motor_current"] + e.k * e.ratio * omega
    np.testing.assert_allclose(log["motor_voltage"], v, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(log["motor_power"], log["motor_voltage"] * log["motor_current"])
    assert np.abs(log["motor_voltage"]).max() <= motor.supply


@pytest.mark.parametrize("inductance", [0.0, 5e-4])
def test_in_the_closed_loop_the_logged_torque_is_mujocos_actuator_force(inductance: float) -> None:
    """Step by step through the compiled loop: after each ``mj_step`` the motors' signals of
    that step equal what MuJoCo's actuator applied (its ``actuator_force`` times ``gear``)."""
    sc = scenario.load("battery-sag", ["duration_s=1", f"motor.inductance_h={inductance}"])
    plant = Plant(sc.plant, timestep=sc.timestep, motor=sc.motor)
    plant.reset(theta=sc.initial.theta)
    m, d = plant.model, plant.data
    law = PPC(sc.controller.ppc)
    law.reset(control_period=sc.control_period)
    compiled = law.compiled()
    ws = workspace.build(sc, compiled, nbody=m.nbody, nv=m.nv, chassis=plant.chassis_id, data=d)
    signals = kn.stage_signals(ws, kn.ACTUATION)
    gear = float(m.actuator_gear[0, 0])
    worst, steps = 0.0, 0
    while kn.advance(m._address, d._address, ws, compiled.step, 1) == 1:
        worst = max(worst, abs(signals[am.TAU] - gear * float(d.actuator_force[0])))
        if inductance:
            assert signals[am.CURRENT] == pytest.approx(float(d.act[0]), rel=1e-12, abs=1e-9)
        steps += 1
    assert steps > 400  # it ran (battery-sag diverges at 0.50 s)
    assert worst < 1e-9


def test_both_hooks_give_the_same_motor_run() -> None:
    sc = scenario.load("motor-limits-fig2", ["duration_s=2", "motor.inductance_h=2e-4"])
    loop, callback = simulate(sc, hook="loop"), simulate(sc, hook="callback")
    for field in loop.log:
        assert loop.log[field].tobytes() == callback.log[field].tobytes(), field


@pytest.mark.parametrize(
    ("argv", "code", "reason"),
    [
        (["check", "motor-limits-fig2"], 0, ""),
        (["check", "battery-sag"], 1, "torque_diverged at t = 0.49"),
        (["check", "battery-sag", "--controller", "lqr"], 0, ""),
    ],
)
def test_each_motor_scenario_passes_or_fails_check_as_its_expect_says(
    argv: list[str], code: int, reason: str, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = scenario.load(argv[1])
    assert ("known-failure" in sc.tags) == (argv[1] == "battery-sag")
    assert sc.motor.enabled
    assert main(argv) == code
    assert reason in capsys.readouterr().out


def test_bad_motor_input_on_the_command_line_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "x.mcap"
    assert main(["run", "paper-fig2", "--set", "motor.current_limit_a=0", "--mcap", str(log)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "segway-mj: error: --set: motor.current_limit_a: must be in [0.001, 100000] A, got 0.0"
    )
    assert not log.exists()


@pytest.mark.parametrize(
    "assignment",
    [
        f"motor.{key}={value!r}"
        for key, (_, low, high, _unit) in scenario._MOTOR.items()
        for value in (low, high)
    ]
    + ["motor.motors=1", f"motor.motors={scenario.MAX_MOTORS}"],
)
def test_the_extremes_of_every_motor_range_really_run(
    assignment: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "motor-limits-fig2", "--set", assignment, "--set", "duration_s=0.5"]
    assert main([*argv, "--no-log"]) in (0, 1)
    captured = capsys.readouterr()
    assert captured.err == "", captured.err
    assert re.search(r"verdict\s+(PASS|FAIL)\b", captured.out), captured.out


def test_a_motor_run_on_a_model_without_the_motor_is_refused() -> None:
    """The drive writes volts: on the ideal torque actuator they would be applied as N·m."""
    sc = scenario.load("motor-limits-fig2")
    law = PPC(sc.controller.ppc).compiled()
    for plant in (Plant(sc.plant), None):
        data = None if plant is None else plant.data
        with pytest.raises(ValueError, match="the motor is on"):
            workspace.build(sc, law, nbody=3, nv=3, chassis=1, data=data)
    ok = Plant(sc.plant, motor=sc.motor)
    workspace.build(sc, law, nbody=3, nv=3, chassis=1, data=ok.data)
