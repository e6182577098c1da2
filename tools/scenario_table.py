"""Print the scenario table of docs/scenarios.md, from fresh runs: python tools/scenario_table.py"""

from segway_mj.report import scenario_table

print(scenario_table(), end="")
