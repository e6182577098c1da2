"""The one module that owns MuJoCo for a single run: load, name lookup, state in, torque out."""

from __future__ import annotations

import copy
import math
import threading
from dataclasses import dataclass
from functools import cache, lru_cache
from pathlib import Path

import mujoco
import numpy as np

from segway_mj.actuation.motor import Equivalent, equivalent
from segway_mj.dynamics import PlantParams, b_from_inertia
from segway_mj.resources import resource_dir
from segway_mj.scenario.motor import MotorParams

MODEL_PATH = resource_dir("models") / "segway.xml"

# Joint order in qpos/qvel: slide x, pitch (theta), relative wheel angle (phi).
_X, _PITCH, _WHEEL = 0, 1, 2


def load_model(
    params: PlantParams | None = None,
    *,
    timestep: float | None = None,
    path: Path = MODEL_PATH,
    sensors: bool = False,
    motor: MotorParams | None = None,
) -> mujoco.MjModel:
    """Compile ``models/segway.xml`` with ``params`` applied through ``MjSpec``.

    The XML stays untouched: masses, lengths, inertias, the rolling tendon's radius
    and the optional motor torque limit are edited in the spec before compiling; an
    enabled ``motor`` makes the wheel's actuator a DC motor (:func:`build_motor`).
    ``sensors=False`` disables MuJoCo's sensors (``mjDSBL_SENSOR``): computing them costs
    every step about 5% of ``mj_step``, and only a run with sensing on reads them.
    """
    p = params or PlantParams()
    spec = _parsed(path)
    if not sensors:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
    spec.option.gravity = [0.0, 0.0, -p.g]
    if timestep is not None:
        spec.option.timestep = timestep

    chassis = spec.body("chassis")
    chassis.pos = [0.0, 0.0, p.r]
    chassis.mass = p.m
    chassis.ipos = [0.0, 0.0, p.l]
    old = np.array(chassis.inertia)
    chassis.inertia = [p.Ib, p.Ib, min(old[2], p.Ib)]  # x, z never excited; keep A + B >= C
    spec.geom("column").pos = [0.0, 0.0, p.l]
    spec.geom("column").size = [0.06, 0.06, p.l]
    spec.geom("handlebar").pos = [0.0, 0.0, 2.0 * p.l]

    wheel = spec.body("wheel")
    wheel.mass = p.M
    wheel.inertia = [p.Iw / 2.0, p.Iw, p.Iw / 2.0]
    for name in ("wheel_left", "wheel_right"):
        g = spec.geom(name)
        g.size = [p.r, g.size[1], 0.0]
    spec.geom("spoke").size = [0.9 * p.r, 0.005, 0.02]

    # The fixed tendon's coefficients carry r: rebuild it (the equality refers to it by name).
    spec.delete(spec.tendon("rolling"))
    tendon = spec.add_tendon(name="rolling")
    tendon.wrap_joint("x", 1.0)
    tendon.wrap_joint("pitch", -p.r)
    tendon.wrap_joint("wheel", -p.r)

    if math.isfinite(p.tau_max):
        ideal = spec.actuator("wheel_motor")
        ideal.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        ideal.ctrlrange = [-p.tau_max, p.tau_max]
    if motor is not None and motor.enabled:
        build_motor(spec, motor)
    return spec.compile()


def build_motor(spec: mujoco.MjSpec, motor: MotorParams) -> None:
    """Make the ``wheel_motor`` actuator of ``spec`` MuJoCo's DC motor, voltage in.

    One actuator stands for the axle's motors (they turn together here): the equivalent
    motor of :func:`segway_mj.actuation.equivalent`, its ``gear`` the ratio times the
    efficiency. The current limit is its ``saturation``, the winding's lag its
    ``inductance``; the motors' friction, through the gearbox, is the ``wheel`` joint's
    ``frictionloss`` (dry) and ``damping`` (viscous). The voltage is not clipped by
    ``ctrlrange``: the drive clips it to the supply (its input also carries the
    efficiency's share of the back-EMF, see :mod:`segway_mj.actuation.motor`).
    """
    dc_motor_on(spec, "wheel_motor", "wheel", equivalent(motor))


def dc_motor_on(spec: mujoco.MjSpec, actuator: str, joint: str, e: Equivalent) -> None:
    """Make ``actuator`` the DC motor ``e`` (the equivalent of the motors it stands for)
    driving ``joint``: its friction, dry and viscous, added to the joint's own (the planar
    model's wheel has none; the 3D model's wheels have their bearings')."""
    act = spec.actuator(actuator)
    act.set_to_dcmotor(
        motorconst=[e.k, e.k],
        resistance=e.resistance,
        saturation=[0.0, e.current_limit, 0.0],
        inductance=[e.inductance, 0.0],
    )
    act.gear = [e.gear, 0.0, 0.0, 0.0, 0.0, 0.0]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE  # the drive clips the voltage
    j = spec.joint(joint)
    j.frictionloss = j.frictionloss + e.frictionloss
    # As stiff as the rolling constraint: with MuJoCo's default softness a dry-friction
    # joint creeps (about 0.2 rad/s on a light rotor) under a torque it should hold.
    j.solref_friction = [0.002, 1.0]
    j.solimp_friction = [0.9999, 0.9999, 0.001, 0.5, 2.0]
    j.damping = [j.damping[0] + e.damping, 0.0, 0.0]  # linear (MuJoCo 4: a, b, c of a polynomial)


_PARSE_LOCK = threading.Lock()


@cache
def _template(path: Path) -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(path))


def _parsed(path: Path) -> mujoco.MjSpec:
    """A fresh spec of the XML at ``path``: a copy of one parsed once (a sweep compiles a
    model per plant; the copy costs a sixth of the parse)."""
    with _PARSE_LOCK:
        return _template(path).copy()


@lru_cache(maxsize=32)  # a compiled model is about 1 MB
def compiled_model(
    params: PlantParams,
    timestep: float | None = None,
    sensors: bool = False,
    motor: MotorParams | None = None,
) -> mujoco.MjModel:
    """:func:`load_model`, compiled once per (parameters, timestep, sensors, motor) and
    shared: a model is read-only while runs step it (each run has its own ``MjData``), so a
    sweep whose runs share a plant compiles it once."""
    if motor is not None and not motor.enabled:
        motor = None  # one model for every disabled motor
    return load_model(params, timestep=timestep, sensors=sensors, motor=motor)


@lru_cache(maxsize=32)
def _base_model(
    tau_max: float, timestep: float | None, sensors: bool, motor: MotorParams | None
) -> mujoco.MjModel:
    """The model every plant of this structure is edited from: the nominal plant, with what
    changes the model's layout or its actuator (the torque limit, the motor) as asked."""
    return load_model(PlantParams(tau_max=tau_max), timestep=timestep, sensors=sensors, motor=motor)


class _Edited:
    """A thread's own copy of a base model, edited in place to one plant at a time."""

    def __init__(self, base: mujoco.MjModel) -> None:
        m = self.model = copy.copy(base)
        self.data = mujoco.MjData(m)  # mj_setConst's scratch
        self.params: PlantParams | None = None
        body = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
        geom = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        self.chassis, self.wheel = body("chassis"), body("wheel")
        self.column, self.handlebar, self.spoke = geom("column"), geom("handlebar"), geom("spoke")
        self.rims = [geom("wheel_left"), geom("wheel_right")]
        tendon = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "rolling")
        self.wraps = int(m.tendon_adr[tendon])
        self.inertia_z = float(np.array(_template(MODEL_PATH).body("chassis").inertia)[2])

    def set(self, p: PlantParams) -> mujoco.MjModel:
        """Write every field :func:`load_model` derives from ``p``, then let MuJoCo recompute
        what it derives from them (``mj_setConst``: subtree masses, inverse weights,
        ``dof_M0``, bounding spheres and boxes, ...). The compiler's statistics that the
        solver reads (``meaninertia``; ``meanmass`` with it) are computed as it computes
        them; ``stat.center``/``extent``/``meansize`` stay the base's: only the viewer and
        the free camera read them, and this model is never drawn."""
        m = self.model
        if p == self.params:
            return m
        m.opt.gravity[:] = [0.0, 0.0, -p.g]
        m.body_pos[self.chassis] = [0.0, 0.0, p.r]
        m.body_mass[self.chassis] = p.m
        m.body_ipos[self.chassis] = [0.0, 0.0, p.l]
        m.body_inertia[self.chassis] = [p.Ib, p.Ib, min(self.inertia_z, p.Ib)]
        m.geom_pos[self.column] = [0.0, 0.0, p.l]
        m.geom_size[self.column] = [0.06, 0.06, p.l]
        m.geom_pos[self.handlebar] = [0.0, 0.0, 2.0 * p.l]
        m.body_mass[self.wheel] = p.M
        m.body_inertia[self.wheel] = [p.Iw / 2.0, p.Iw, p.Iw / 2.0]
        for g in self.rims:
            m.geom_size[g, 0] = p.r
        m.geom_size[self.spoke] = [0.9 * p.r, 0.005, 0.02]
        m.wrap_prm[self.wraps : self.wraps + 3] = [1.0, -p.r, -p.r]  # x, pitch, wheel
        d = self.data
        mujoco.mj_setConst(m, d)
        # mj_setConst leaves M at qpos0 in ``d``, which the compiler's statistics read.
        m.stat.meanmass = sum(float(x) for x in m.body_mass[1:]) / (m.nbody - 1)
        diagonal = [float(d.M[int(a + n - 1)]) for a, n in zip(m.M_rowadr, m.M_rownnz, strict=True)]
        m.stat.meaninertia = sum(diagonal, 0.0) / m.nv
        self.params = p
        return m


_EDITED = threading.local()


def thread_model(
    params: PlantParams,
    timestep: float | None = None,
    sensors: bool = False,
    motor: MotorParams | None = None,
) -> mujoco.MjModel:
    """The physics of :func:`compiled_model` ``(params, timestep, sensors, motor)``, bit for
    bit (tested), in this thread's own model: a copy of a base model edited to ``params``
    (tens of µs) instead of a compile (about a millisecond, with the GIL held). What a sweep
    steps: its runs differ in plant values, not in the model's layout. The model is this
    thread's, valid until its next call; never share it with another thread."""
    if motor is not None and not motor.enabled:
        motor = None
    key = (params.tau_max, timestep, sensors, motor)
    models: dict[tuple[object, ...], _Edited] = _EDITED.__dict__.setdefault("models", {})
    edited = models.get(key)
    if edited is None:
        if len(models) >= 8:  # a sweep over the structure itself: keep a few
            models.clear()
        edited = models[key] = _Edited(_base_model(*key))
    return edited.set(params)


@dataclass(frozen=True)
class Part:
    """One drawn shape of the model, in its body's frame (what Rerun and Foxglove draw).

    ``kind`` is ``"box"`` (``size`` = half extents) or ``"cylinder"`` (``size`` = radius,
    half length, 0; axis along the part's local z). ``quat`` is wxyz, as in MuJoCo.
    """

    name: str
    body: str
    kind: str
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


class Plant:
    """A compiled Segway model and its data, read and written through named accessors.

    Angles in rad, lengths in m, torques in N·m. ``theta`` is the body's tilt from
    vertical (positive toward +x); ``wheel_angle`` the absolute wheel angle θw.
    """

    def __init__(
        self,
        params: PlantParams | None = None,
        *,
        timestep: float | None = None,
        sensors: bool = False,
        motor: MotorParams | None = None,
    ):
        self.params = params or PlantParams()
        self.sensors = sensors  # MuJoCo's sensors computed (sensing on), else disabled
        # The wheel's DC motor, when enabled; None: the ideal torque actuator.
        self.motor = motor if motor is not None and motor.enabled else None
        self.model = compiled_model(self.params, timestep, sensors, self.motor)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.chassis_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "chassis")
        self.motor_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "wheel_motor")
        pitch = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "pitch")
        self.pitch_qpos = int(m.jnt_qposadr[pitch])
        if self.pitch_qpos != _PITCH or m.nq != 3 or m.nv != 3:
            raise ValueError(f"{MODEL_PATH}: expected joints x, pitch, wheel in that order")
        self.reset()
        self._inertia = self.inertia_coefficients()

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    # Map from the paper's coordinates p = (θw, θ) to MuJoCo's q = (x, pitch, φ): q = T p.
    @property
    def coordinate_map(self) -> np.ndarray:
        r = self.params.r
        return np.array([[r, 0.0], [0.0, 1.0], [1.0, -1.0]])

    def reset(
        self, *, theta: float = 0.0, theta_dot: float = 0.0, x: float = 0.0, v: float = 0.0
    ) -> None:
        """Put the Segway in a state that satisfies the rolling constraint exactly."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        r = self.params.r
        self.data.qpos[:] = [x, theta, x / r - theta]
        self.data.qvel[:] = [v, theta_dot, v / r - theta_dot]
        mujoco.mj_forward(self.model, self.data)

    # Named read-only accessors.
    def time(self) -> float:
        return float(self.data.time)

    def theta(self) -> float:
        return float(self.data.qpos[_PITCH])

    def theta_dot(self) -> float:
        return float(self.data.qvel[_PITCH])

    def wheel_angle(self) -> float:
        return float(self.data.qpos[_PITCH] + self.data.qpos[_WHEEL])

    def wheel_rate(self) -> float:
        return float(self.data.qvel[_PITCH] + self.data.qvel[_WHEEL])

    def x(self) -> float:
        return float(self.data.qpos[_X])

    def v(self) -> float:
        return float(self.data.qvel[_X])

    def set_torque(self, tau: float) -> None:
        self.data.ctrl[self.motor_id] = tau

    def set_disturbance(
        self, *, pitch_torque: float = 0.0, fx: float = 0.0, fz: float = 0.0
    ) -> None:
        """External wrench on the body at its centre of mass (world frame)."""
        w = self.data.xfrc_applied[self.chassis_id]
        w[:] = 0.0
        w[0], w[2], w[4] = fx, fz, pitch_torque

    def parts(self) -> list[Part]:
        """The chassis' and the wheel's geoms, sizes as compiled (after any override)."""
        m = self.model
        kinds = {mujoco.mjtGeom.mjGEOM_BOX: "box", mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder"}
        out = []
        for g in range(m.ngeom):
            body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
            kind = kinds.get(int(m.geom_type[g]))
            if body not in ("chassis", "wheel") or kind is None:
                continue
            out.append(
                Part(
                    name=mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g),
                    body=body,
                    kind=kind,
                    pos=tuple(float(v) for v in m.geom_pos[g]),  # type: ignore[arg-type]
                    quat=tuple(float(v) for v in m.geom_quat[g]),  # type: ignore[arg-type]
                    size=tuple(float(v) for v in m.geom_size[g]),  # type: ignore[arg-type]
                    rgba=tuple(float(v) for v in m.geom_rgba[g]),  # type: ignore[arg-type]
                )
            )
        return out

    def reduced_dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's mass matrix and bias force mapped to p = (θw, θ): ``(Tᵀ M T, Tᵀ c)``."""
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        T = self.coordinate_map
        return T.T @ M @ T, T.T @ self.data.qfrc_bias

    def inertia_coefficients(self) -> tuple[float, float, float]:
        """(m11, m12, m22) read off MuJoCo's mass matrix at θ = 0 (state left unchanged).

        Calls ``mj_forward``: not while a control callback is installed.
        """
        qpos, qvel = self.data.qpos.copy(), self.data.qvel.copy()
        self.data.qpos[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        Mp, _ = self.reduced_dynamics()
        self.data.qpos[:], self.data.qvel[:] = qpos, qvel
        mujoco.mj_forward(self.model, self.data)
        return float(Mp[0, 0]), float(Mp[0, 1]), float(Mp[1, 1])

    def b_of_theta(self, theta: np.ndarray) -> np.ndarray:
        r"""The plant's true control coefficient $b(\theta)$ from MuJoCo's inertia.

        In the paper's coordinates the mass matrix is $[[m_{11}, m_{12}\cos\theta],
        [m_{12}\cos\theta, m_{22}]]$ (checked in the tests), so its θ = 0 values give
        $b = (m_{11} + m_{12}\cos\theta)/(m_{11} m_{22} - m_{12}^2\cos^2\theta)$.
        """
        return b_from_inertia(*self._inertia, theta)

    def linearize(
        self, *, control_period: float | None = None, eps: float = 1e-6
    ) -> tuple[np.ndarray, np.ndarray]:
        """Discrete-time linearization at upright from ``mjd_transitionFD``.

        Returns ``(A, B)`` for the state (θ, θ', θw, θw') over one control period
        (a whole number of physics steps, torque held): shapes (4, 4), (4, 1).
        """
        # A private copy: the tolerance is changed below, and the shared model may be
        # stepping in other threads meanwhile.
        m = copy.copy(self.model)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_forward(m, d)
        nv = m.nv
        A = np.zeros((2 * nv, 2 * nv))
        B = np.zeros((2 * nv, m.nu))
        # A perturbation of size eps changes the rolling constraint's force by less than the
        # solver's tolerance: warm-started, it stops at once and B comes out as if the wheel
        # were free (or zero). Solving to full iterations gives the true derivative.
        m.opt.tolerance = 0.0
        mujoco.mjd_transitionFD(m, d, eps, True, A, B, None, None)
        # MuJoCo's state is (dq, qvel) = S p with p = (θw, θ, θw', θ'); reduce by least squares.
        T = self.coordinate_map
        S = np.zeros((2 * nv, 4))
        S[:nv, :2] = T
        S[nv:, 2:] = T
        P = np.linalg.pinv(S)
        Ar, Br = P @ A @ S, P @ B
        # Reorder (θw, θ, θw', θ') -> (θ, θ', θw, θw').
        order = [1, 3, 0, 2]
        Ar, Br = Ar[np.ix_(order, order)], Br[order, :]
        n = 1 if control_period is None else round(control_period / self.timestep)
        An, Bn = np.eye(4), np.zeros((4, 1))
        for _ in range(n):
            An, Bn = Ar @ An, Ar @ Bn + Br
        return An, Bn


@cache
def parts_of(params: PlantParams) -> tuple[Part, ...]:
    """The drawn shapes of the model compiled with ``params`` (compiled once per parameters,
    however many sinks draw it)."""
    return tuple(Plant(params).parts())


@dataclass(frozen=True)
class DesignPlant:
    """The plant a model-based law is designed on (``controller.design_plant``), over the
    scenario's physics step and control period; linearizations are computed once per
    design and shared (a sweep over the true plant designs its laws once)."""

    params: PlantParams
    timestep: float
    control_period: float

    def linearization(self) -> tuple[np.ndarray, np.ndarray]:
        A, B = _linearization(self.params, self.timestep, self.control_period)
        return A.copy(), B.copy()

    def disturbance_input(self) -> np.ndarray:
        from segway_mj.controllers.design import pitch_disturbance_input

        return pitch_disturbance_input(self.params, self.control_period)


@lru_cache(maxsize=256)
def _linearization(
    params: PlantParams, timestep: float, control_period: float
) -> tuple[np.ndarray, np.ndarray]:
    return Plant(params, timestep=timestep).linearize(control_period=control_period)
