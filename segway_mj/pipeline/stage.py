"""A stage of the pipeline, and the pipeline of stages between the plant and MuJoCo's
``ctrl``, as a compiled run's workspace holds them (data only: the stages' own modules
make them, :mod:`segway_mj.native.workspace` lays them out)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from segway_mj.pipeline import slots as sl


@dataclass(frozen=True)
class Stage:
    """One stage of the pipeline as the workspace holds it.

    ``kind`` selects the compiled code (0: off, the ``ideal`` estimator, a pass-through:
    the stage then costs one comparison per step); ``data`` is its region's initial contents
    (parameters, then memory; copied per run); ``signals`` and ``units`` name what the stage
    writes to its logged signals at every step (logged after the law's internals).
    """

    kind: int = 0
    data: np.ndarray = field(default_factory=lambda: np.zeros(0))
    signals: tuple[str, ...] = ()
    units: tuple[str, ...] = ()


@dataclass(frozen=True)
class Pipeline:
    """The stages between the plant and MuJoCo's ``ctrl``, in the order a step runs them:
    plant state -> sensing -> estimator -> (the law) -> actuation (``plant``: off on the
    planar model; on the 3D model it also drives the wheels, see
    :mod:`segway_mj.world.stage`)."""

    sensing: Stage = field(default_factory=Stage)
    estimator: Stage = field(default_factory=Stage)
    actuation: Stage = field(default_factory=Stage)
    plant: Stage = field(default_factory=Stage)
    reference: Stage = field(default_factory=Stage)

    @property
    def stages(self) -> tuple[tuple[int, Stage], ...]:
        """(header base slot, stage) of each stage, in order."""
        return (
            (sl.PLANT, self.plant),
            (sl.SENSING, self.sensing),
            (sl.ESTIMATOR, self.estimator),
            (sl.ACTUATION, self.actuation),
            (sl.REFERENCE, self.reference),  # last: the other stages' rows stay as they were
        )

    @property
    def signals(self) -> dict[str, str]:
        """Every logged signal of the run, in row order, and its unit."""
        return {
            name: unit
            for _, stage in self.stages
            for name, unit in zip(stage.signals, stage.units, strict=True)
        }
