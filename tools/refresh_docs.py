"""Regenerate what docs/ quotes from runs: python tools/refresh_docs.py [--tables]

The scenario table of docs/scenarios.md and the league table of the `paper` suite in
docs/league.md (tests check both are current), the `real-world` suite's table of every law
on every scenario in docs/world.md, and docs/reproduction.md with docs/figures/ (segway-mj
figures --report); ``--tables``: the pages' tables only.
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from segway_mj.cli import main  # noqa: E402
from segway_mj.report import scenario_table  # noqa: E402
from segway_mj.studies import league  # noqa: E402

DOCS = ROOT / "docs"


def replace_between(page: str, start_text: str, end_text: str, new: str) -> None:
    """Replace what docs/PAGE holds after ``start_text`` up to ``end_text`` with ``new``."""
    path = DOCS / page
    text = path.read_text(encoding="utf-8")
    start = text.index(start_text) + len(start_text)
    end = text.index(end_text, start)
    path.write_text(text[:start] + new + text[end:], encoding="utf-8")


# the scenario table: from its header row to the blank line after it
text = (DOCS / "scenarios.md").read_text(encoding="utf-8")
start = text.index("| scenario | tags | what | PPC | LQR |")
end = text.index("\n\n", start)
text = text[:start] + scenario_table().rstrip("\n") + text[end:]
(DOCS / "scenarios.md").write_text(text, encoding="utf-8")
suite = league.load_suite("paper")
rows, _ = league.run_league(league.jobs(suite, league.parse_entrants(",".join(league.LAWS))))
replace_between("league.md", "<!-- league:paper -->", "<!-- /league -->",
                "\n" + league.markdown(suite, rows))  # fmt: skip

LABELS = {"ppc": "PPC", "ppc_outer": "ppc_outer", "lqr": "LQR", "lqi": "LQI", "pid": "PID",
          "smc": "SMC", "hinf": "H∞", "mpc": "MPC", "mrac": "MRAC"}  # fmt: skip


def cell(row: dict) -> str:
    """✓ balanced, "up" completed without settling, ✗ how and when it ended."""
    if row["balanced"]:
        return "✓"
    if row["status"] == "completed":
        return "up"
    kind, _, at = row["reason"].partition(" at t = ")
    word = "fell" if kind == "fell" else "div."
    return f"✗ {word} {float(at.split()[0]):.2f} s"


world = league.load_suite("real-world")
order = ["ppc", "ppc_outer", "lqr", "lqi", "pid", "smc", "hinf", "mpc", "mrac"]
rows, _ = league.run_league(league.jobs(world, league.parse_entrants(",".join(order))))
by = {(r["scenario"], r["controller"]): r for r in rows}
lines = ["| scenario | " + " | ".join(LABELS[c] for c in order) + " |"]
lines.append("|---|" + "---|" * len(order))
for run in world.runs:
    name = run.label
    lines.append(f"| `{name}` | " + " | ".join(cell(by[name, c]) for c in order) + " |")
replace_between("world.md", "<!-- league:real-world -->", "<!-- /league:real-world -->",
                "\n" + "\n".join(lines) + "\n")  # fmt: skip
if "--tables" in sys.argv[1:]:
    sys.exit(0)
sys.exit(
    main(
        [
            "figures",
            "--out",
            str(ROOT / "docs" / "figures"),
            "--report",
            str(ROOT / "docs" / "reproduction.md"),
        ]
    )
)
