"""The notebook API: load a scenario, run it with any controller, get tables back.

>>> from segway_mj import api
>>> sc = api.load("paper-fig2", **{"plant.m": 40, "duration_s": 2})
>>> r = api.run(sc, "lqr")
>>> r.verdict.passed, r.table["theta"].abs().max()

Tables are :class:`pandas.DataFrame` when pandas is installed (the ``rl`` extra), else
:class:`pyarrow.Table`. A run's table has the columns of the MCAP's ``/segway/state``
(:data:`segway_mj.sim.STATE_FIELDS`, one row per control step) followed by the run's
pipeline signals (sensing, estimator, motor), as ``segway-mj run`` logs them.
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from segway_mj import scenario as scenario_mod
from segway_mj.controllers import Controller
from segway_mj.evaluate import Summary, Verdict, judge, summarize
from segway_mj.result import Event, RunResult
from segway_mj.scenario import Scenario

__all__ = ["Run", "league", "load", "run", "sweep", "table"]


def table(columns: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> Any:
    """A table of ``columns`` (name -> array) or of rows (a list of dicts): a
    ``pandas.DataFrame`` if pandas is installed, else a ``pyarrow.Table``."""
    try:
        import pandas as pd
    except ImportError:
        import pyarrow as pa

        if isinstance(columns, Mapping):
            return pa.table(dict(columns))
        return pa.Table.from_pylist(list(columns))
    if isinstance(columns, Mapping):
        return pd.DataFrame(dict(columns))
    return pd.DataFrame(list(columns))


def _assignments(overrides: Mapping[str, Any]) -> list[str]:
    """``{"plant.m": 40}`` -> ``["plant.m=40"]``: the values written as TOML, as ``--set``
    takes them (a string is quoted)."""
    return [f"{k}={scenario_mod._toml_value(v)}" for k, v in overrides.items()]


def load(
    name_or_path: str | Path,
    overrides: Mapping[str, Any] | None = None,
    /,
    **more: Any,
) -> Scenario:
    """The scenario ``name_or_path`` (a registry name or a TOML file) with overrides.

    Overrides are dotted ``--set`` keys with Python values, given as a dict, as keywords, or
    both (``load("paper-fig2", {"plant.m": 40}, duration_s=2)``; keywords win). Bad input
    raises :class:`segway_mj.scenario.ScenarioError` naming the key and the rule.
    """
    merged = {**(overrides or {}), **more}
    return scenario_mod.load(name_or_path, _assignments(merged))


@dataclass
class Run:
    """One finished run: the scenario, the result and its log as a table.

    ``table``: one row per control step, the MCAP's ``/segway/state`` columns then the
    pipeline's signals; ``summary`` and ``verdict`` are what ``segway-mj run`` prints;
    ``events`` what it reports (a fall, leaving ρ1, ...), the verdict last.
    """

    scenario: Scenario
    result: RunResult
    summary: Summary
    verdict: Verdict

    @property
    def table(self) -> Any:
        return table(self.result.log)

    @property
    def events(self) -> list[Event]:
        v = self.verdict
        text = "PASS" if v.passed else "FAIL: " + "; ".join(v.failures)
        return [*self.result.events, Event(self.result.stats.duration, "verdict", text)]

    @property
    def passed(self) -> bool:
        return self.verdict.passed


def with_controller(sc: Scenario, name: str) -> Scenario:
    """``sc`` driven by the built-in law or ``module:Class`` ``name`` (with that law's
    default gains; ``[controller.custom]`` kept for a ``module:Class``), as ``--controller``."""
    spec = dataclasses.replace(sc.controller, type=name, gains=())
    # The same validation as --controller: a bad name is a ScenarioError naming it.
    from segway_mj.controllers import load_controller_class
    from segway_mj.controllers.catalog import LAWS

    if name not in LAWS:
        try:
            load_controller_class(name)
        except Exception as exc:
            raise scenario_mod.ScenarioError("controller", name, str(exc)) from None
    return dataclasses.replace(sc, controller=spec)


def run(
    scenario: Scenario | str | Path,
    controller: Controller | str | None = None,
    *,
    hook: str = "loop",
) -> Run:
    """Run ``scenario`` (a :class:`Scenario`, or a name/path loaded as is) once.

    ``controller``: None for the scenario's own, a built-in law's name (``"lqr"``) or
    ``"module:Class"`` (imported: that runs its module's code), or a controller object
    (anything :class:`Controller` describes).
    """
    from segway_mj.sim import simulate

    sc = scenario if isinstance(scenario, Scenario) else load(scenario)
    obj: Controller | None = None
    if isinstance(controller, str):
        sc = with_controller(sc, controller)
    else:
        obj = controller
    result = simulate(sc, controller=obj, hook=hook)
    summary = summarize(result)
    return Run(sc, result, summary, judge(result, summary))


def sweep(spec: str | Path, *, output: str | Path | None = None, workers: int = 0) -> Any:
    """Run the sweep ``spec`` (a name in ``scenarios/sweeps`` or a TOML file) and return its
    results table (one row per run, the columns of ``segway-mj sweep``'s Parquet file).

    ``output``: the Parquet file to keep (and resume from); by default a temporary one.
    ``workers``: 0 one per core, 1 sequential. A ``module:Class`` controller or estimator the
    sweep names is imported (that runs its module's code), as by ``segway-mj sweep``.
    """
    from segway_mj.studies import sweep as sweep_mod

    sw = sweep_mod.load(spec)
    runner = sweep_mod.local_runner(workers)
    if output is not None:
        done = sweep_mod.run_sweep(sw, Path(output), runner, progress=False, workers=workers)
        return table(done["rows"])
    with tempfile.TemporaryDirectory(prefix="segway-mj-sweep-") as tmp:
        done = sweep_mod.run_sweep(
            sw, Path(tmp) / "results.parquet", runner, progress=False, workers=workers
        )
    return table(done["rows"])


def league(
    suite: str | Path,
    controllers: str | Sequence[str],
    *,
    workers: int = 0,
) -> Any:
    """Run every controller on every run of ``suite`` (a name in ``scenarios/suites`` or a
    TOML file) and return the league's rows (one per controller and suite run, the columns
    of ``segway-mj league``'s table). ``controllers``: ``"ppc,lqr"`` or a list of built-in
    laws, ``module:Class`` names (imported: that runs their code) and tuned-gain overlays,
    as ``--controllers`` takes them.
    Rank them with :func:`segway_mj.studies.league.standings` (``df.to_dict("records")``).
    """
    from segway_mj.studies import league as league_mod

    text = controllers if isinstance(controllers, str) else ",".join(controllers)
    entrants = league_mod.parse_entrants(text)
    rows, _ = league_mod.run_league(
        league_mod.jobs(league_mod.load_suite(suite), entrants), workers=workers
    )
    return table(rows)
