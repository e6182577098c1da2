r"""A verdict that must not rest on a knife edge: a scenario run as seeded copies.

Copy 0 is the scenario as written. Copy :math:`k = 1 \dots N-1` starts with the tilt
:math:`\theta(0) + k \cdot 10^{-9}` rad (:data:`PERTURBATION`, far below any sensor or any
physical meaning) and, where the world has a height field (``[world.bumps]``), its seed
:math:`+k`. A verdict that flips between copies (or between two MuJoCo releases, whose last
bits differ by as little) is a property of the scenario, not of the controller: ``check
--ensemble N`` prints the share that passes, and ``[expect] min_pass_share`` asks for one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from segway_mj.scenario import Scenario

PERTURBATION = 1e-9  # rad of initial tilt between two copies


def copies(scenario: Scenario, n: int) -> list[Scenario]:
    """The ``n`` seeded copies of ``scenario`` (the first is ``scenario`` itself)."""
    if n < 1:
        raise ValueError(f"an ensemble needs n >= 1 copies, got {n!r}")
    out = [scenario]
    options = scenario.world.options
    for k in range(1, n):
        initial = replace(scenario.initial, theta=scenario.initial.theta + k * PERTURBATION)
        world = scenario.world
        if options.bumps is not None:
            bumps = replace(options.bumps, seed=(options.bumps.seed + k) % 2**32)
            world = replace(world, options=replace(options, bumps=bumps))
        out.append(replace(scenario, initial=initial, world=world))
    return out


@dataclass(frozen=True)
class EnsembleVerdict:
    """How the copies fared: ``passed`` of ``n``, against the share ``required``."""

    passed: int
    n: int
    required: float

    @property
    def share(self) -> float:
        return self.passed / self.n

    @property
    def holds(self) -> bool:
        return self.share >= self.required

    def describe(self) -> str:
        sign = ">=" if self.holds else "<"
        return (
            f"{self.passed}/{self.n} copies pass (share {self.share:.2f} {sign} {self.required:g})"
        )


def judge_ensemble(
    scenario: Scenario, n: int, passes: Callable[[Scenario], Any]
) -> tuple[EnsembleVerdict, list[Any]]:
    """Run ``passes(copy)`` (truthy when the copy passes; what it returns is kept) on every
    copy; the verdict against ``scenario.expect.min_pass_share``."""
    results = [passes(c) for c in copies(scenario, n)]
    verdict = EnsembleVerdict(sum(bool(r) for r in results), n, scenario.expect.min_pass_share)
    return verdict, results
