"""Gain tuning with Optuna: the league score on a suite, the envelope as a hard constraint,
the study in a database (SQLite by default) so it can be stopped, resumed and inspected."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from segway_mj import signals
from segway_mj.controllers.catalog import LAWS
from segway_mj.outputs import atomic_output
from segway_mj.scenario import ScenarioError
from segway_mj.studies import league

SAMPLERS = ("tpe", "cmaes")
INFEASIBLE = -1.0  # below every feasible score (scores are >= 0)


@dataclass(frozen=True)
class Outcome:
    """A study after this call: its best gains and score, how many trials it holds."""

    study_name: str
    best_params: dict[str, float]
    best_score: float
    default_score: float
    trials: int
    ran: int


def check_controller(name: str) -> None:
    if name not in LAWS:
        raise ScenarioError(
            "tune", name, f"not a built-in law ({', '.join(LAWS)}): only they declare ranges"
        )
    if not LAWS[name].tune:
        raise ScenarioError("tune", name, "declares no gain ranges to search")


def _entrant(name: str, params: dict[str, Any], label: str) -> league.Entrant:
    sets = tuple(f"controller.{name}.{k}={v!r}" for k, v in params.items())
    return league.Entrant(label, name, sets)


def evaluate(
    name: str, params: dict[str, Any], suite: league.Suite, workers: int, client: Any = None
) -> float:
    """The league score of ``name`` with ``params`` on ``suite`` (its runs on this
    machine's ``workers``, or on a Dask ``client``'s cluster); :data:`INFEASIBLE` if any
    run leaves the ρ1 envelope."""
    jobs = league.jobs(suite, [_entrant(name, params, name)])
    rows, interrupted = league.run_league(jobs, workers=workers, client=client)
    if interrupted:  # the league kept what finished; the study stops as the signal asks
        signum = signals.received()
        raise signals.Interrupted(signum) if signum is not None else KeyboardInterrupt
    if any(not (r.get("envelope_margin", -1.0) > 0.0) for r in rows):
        return INFEASIBLE
    return float(league.standings(rows)[0]["score"])


def _sampler(kind: str, seed: int) -> Any:
    import optuna

    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    return optuna.samplers.TPESampler(seed=seed)


def resumed_seed(seed: int, held: int) -> int:
    """The sampler's seed for a study of ``seed`` that already holds ``held`` trials (any
    state): ``seed`` itself for a new study, else a seed drawn from both, so resumed trials
    are new proposals and a resumed study is still reproducible."""
    import numpy as np

    if held == 0:
        return seed
    return int(np.random.SeedSequence([seed, held]).generate_state(1)[0])


def check_study(study: Any, name: str, suite: league.Suite, storage: str, study_name: str) -> None:
    """Refuse a study that holds another law's or another suite's trials (its ``law`` and
    ``suite`` user attributes; a study written before they were kept: its gains' names)."""
    attrs = study.user_attrs
    trials = study.get_trials(deepcopy=False)
    if not trials and not attrs:
        return
    law, on = attrs.get("law"), attrs.get("suite")
    if law is None:
        keys = {k for t in trials for k in t.params}
        if not keys <= {k for k, *_ in LAWS[name].tune}:
            law = next((n for n, lw in LAWS.items() if keys <= {k for k, *_ in lw.tune}), "?")
    if (law is not None and law != name) or (on is not None and on != suite.name):
        raise ScenarioError(
            storage,
            f"study {study_name!r}",
            f"holds the trials of {law or name!r} on suite {on or '?'!r}, not {name!r} on "
            f"{suite.name!r}: choose another --study (or --storage)",
        )


def _defaults(name: str) -> dict[str, Any]:
    g = LAWS[name].gains()
    return {k: getattr(g, k) for k, *_ in LAWS[name].tune}


def _suggest(trial: Any, name: str) -> dict[str, Any]:
    g = LAWS[name].gains()
    types = {f.name: f.type for f in fields(g)}
    out: dict[str, Any] = {}
    for key, low, high, log in LAWS[name].tune:
        if types.get(key) in (int, "int"):
            out[key] = trial.suggest_int(key, int(low), int(high), log=log)
        else:
            out[key] = trial.suggest_float(key, low, high, log=log)
    return out


def run(
    name: str,
    suite: league.Suite,
    *,
    trials: int,
    storage: str,
    study_name: str | None = None,
    sampler: str = "tpe",
    seed: int = 0,
    workers: int = 0,
    on_trial: Callable[[int, float, float], None] | None = None,
    client: Any = None,
) -> Outcome:
    """Run the study up to ``trials`` finished trials (a resumed study runs only the rest).
    The first trial of a new study is the law's defaults, so the best is never worse.

    With a Dask ``client`` each trial's runs are the cluster's tasks; the trials stay one
    after the other, as on one machine, so a seeded study is the same wherever it ran (the
    sampler sees every result before it proposes the next gains)."""
    import optuna

    check_controller(name)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study_name = study_name or f"{name}-{suite.name}"
    with signals.held():  # the study's database is written whole or not at all
        study = optuna.create_study(
            storage=storage,
            study_name=study_name,
            sampler=_sampler(sampler, seed),
            direction="maximize",
            load_if_exists=True,
        )
        held = study.get_trials(deepcopy=False)
        check_study(study, name, suite, storage, study_name)
        if not held:
            study.set_user_attr("law", name)
            study.set_user_attr("suite", suite.name)
            study.enqueue_trial(_defaults(name), user_attrs={"defaults": True})
    # A resumed study's sampler is seeded anew from the seed and the trials it holds: the
    # same seed would propose the gains of the first trials again.
    if held:
        study.sampler = _sampler(sampler, resumed_seed(seed, len(held)))
    complete = optuna.trial.TrialState.COMPLETE
    done = len(study.get_trials(deepcopy=False, states=(complete,)))
    todo = max(0, trials - done)

    for _ in range(todo):
        trial = _one_trial(study, name, suite, workers, client)
        if on_trial is not None and trial.value is not None:
            on_trial(trial.number, float(trial.value), float(study.best_value))
    finished = study.get_trials(deepcopy=False, states=(complete,))
    default_trials = [t for t in finished if t.user_attrs.get("defaults")]
    best = study.best_trial
    assert best.value is not None
    return Outcome(
        study_name=study_name,
        best_params=dict(best.params),
        best_score=float(best.value),
        default_score=float(default_trials[0].value or 0.0) if default_trials else math.nan,
        trials=len(finished),
        ran=todo,
    )


def _one_trial(study: Any, name: str, suite: league.Suite, workers: int, client: Any) -> Any:
    """Ask, evaluate, tell: the finished trial. Only the evaluation is open to a stop
    signal: asking and telling write the study's database, and a signal that cut them
    short (as Optuna's own ``optimize`` lets it) left its bookkeeping half done. A stopped
    trial is told failed, so the database never keeps one running."""
    trial = None
    try:
        with signals.held():
            trial = study.ask()
            params = _suggest(trial, name)
        score = evaluate(name, params, suite, workers, client)
        with signals.held():
            trial.set_user_attr("feasible", score != INFEASIBLE)
            frozen = study.tell(trial, score)
            trial = None  # told: a signal raised on leaving the block finds nothing to undo
        return frozen
    except BaseException:
        if trial is not None:
            import optuna

            with signals.held():
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
        raise


def write_overlay(path: Path, name: str, outcome: Outcome, suite: league.Suite) -> None:
    """The best gains as a scenario overlay (``--set-file``, league entrant), atomically."""
    lines = [
        f"# segway-mj tune {name} --suite {suite.name}: study {outcome.study_name!r}, "
        f"{outcome.trials} trials",
        f"# score {outcome.best_score:.3f} (defaults: {outcome.default_score:.3f}); "
        "league score definition in the README",
        "",
        "[controller]",
        f'type = "{name}"',
        "",
        f"[controller.{name}]",
        *(f"{k} = {v!r}" for k, v in outcome.best_params.items()),
        "",
    ]
    with atomic_output(path) as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
