"""Your own estimator: the Protocol a ``module:Class`` estimator implements, and its loader."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from segway_mj.controllers.base import ControllerLoadError, load_controller_class
from segway_mj.scenario import ESTIMATOR_TYPES, EstimatorSpec


@runtime_checkable
class Estimator(Protocol):
    """Measurements in, the law's state out.

    The simulation calls ``reset`` once before a run, then ``__call__`` once per control
    period with the measurements as they are held at that step (floats, SI units):

    t : time since the start of the run, s.
    gyro : the IMU's pitch rate, rad/s.
    accel_x, accel_z : the IMU's specific force along the body's x and z axes, m/s² (the
        IMU sits at the axle; upright at rest it reads (0, g)).
    encoder : the wheel's angle relative to the body, rad (on the 3D model the mean of both
        wheels' encoders).

    Returns (θ, θ', θw, θw'), rad and rad/s, as the :class:`~segway_mj.Controller` takes
    them. ``[estimator.custom]`` keys go to the constructor. A Python estimator makes the
    run call the controller from Python too (its ``__call__``, not a compiled law).
    """

    def reset(self, *, control_period: float) -> None: ...

    def __call__(
        self, t: float, gyro: float, accel_x: float, accel_z: float, encoder: float
    ) -> tuple[float, float, float, float]: ...


def make_estimator(spec: EstimatorSpec) -> Any:
    """The scenario's ``module:Class`` estimator, built with ``[estimator.custom]``."""
    if ":" not in spec.type:  # a built-in estimator is a stage, not a class
        raise ControllerLoadError(
            f"estimator {spec.type!r}: expected 'module:Class' (the built-in ones, "
            f"{', '.join(ESTIMATOR_TYPES)}, are stages of the pipeline)"
        )
    try:
        cls = load_controller_class(spec.type)
    except ControllerLoadError as exc:
        text = str(exc)
        raise ControllerLoadError(
            "estimator"
            + text.removeprefix("controller").replace("segway_mj.Controller", "segway_mj.Estimator")
        ) from None
    try:
        return cls(**dict(spec.custom))
    except TypeError as exc:
        raise ControllerLoadError(f"estimator {spec.type!r}: [estimator.custom]: {exc}") from None
    except Exception as exc:  # the user's constructor failing is the user's input
        raise ControllerLoadError(
            f"estimator {spec.type!r}: its constructor raised {type(exc).__name__}: {exc}"
        ) from None
