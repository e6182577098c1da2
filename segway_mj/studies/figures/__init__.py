"""The paper's Figs. 2–7 from this testbed's runs, a check of Eq. 1, and the reproduction report.

The package's rooms: :mod:`~segway_mj.studies.figures.runs` (the runs, Eq. 1 integrated),
:mod:`~segway_mj.studies.figures.drawing` (the figures) and
:mod:`~segway_mj.studies.figures.reproduction` (the report, the paper's claims checked, the
command). Their names are all here: ``from segway_mj.studies.figures import main_figures``.
"""

from segway_mj.studies.figures.drawing import (
    FIGURES,
    Figure,
    draw,
    fig_b,
    fig_compare,
    fig_disturbance,
    fig_eq1,
    fig_rider,
    fig_state,
    fig_zeta0,
    write_figures,
)
from segway_mj.studies.figures.reproduction import (
    NOT_EVALUATED,
    PER_FIGURE,
    TABLE_HEAD,
    _claims,
    main_figures,
    report,
)
from segway_mj.studies.figures.runs import (
    DEG,
    DISTURBANCE_SWEEP,
    FAST_DURATION,
    FAST_DURATION_FIG7,
    PAPER_RUNS,
    ZETA0_SWEEP,
    Runs,
    integrate_eq1,
    run_all,
)

__all__ = [
    "DEG",
    "DISTURBANCE_SWEEP",
    "FAST_DURATION",
    "FAST_DURATION_FIG7",
    "FIGURES",
    "NOT_EVALUATED",
    "PAPER_RUNS",
    "PER_FIGURE",
    "TABLE_HEAD",
    "ZETA0_SWEEP",
    "Figure",
    "Runs",
    "_claims",
    "draw",
    "fig_b",
    "fig_compare",
    "fig_disturbance",
    "fig_eq1",
    "fig_rider",
    "fig_state",
    "fig_zeta0",
    "integrate_eq1",
    "main_figures",
    "report",
    "run_all",
    "write_figures",
]
