"""docs/errors.md lists every error a user can meet: each rule raised in the code is there.

The rule of a ``ScenarioError(source, key, rule)``, a ``_Reader.fail(key, rule)``, a
``ParameterError(key, rule)`` or a ``LogError(message)`` is found by parsing the package
with ``ast``; its first literal fragment (the text before the first ``{...}``, or after it
when the message starts with one) must appear in the doc. A new message fails this test
until it gets its line in docs/errors.md.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "errors.md"

# Error class (or method) -> index of the positional argument that holds the rule.
RULE_ARG = {"ScenarioError": 2, "fail": 1, "ParameterError": 1, "LogError": 0}


def _first_fragment(node: ast.expr) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        text = node.value
    elif isinstance(node, ast.JoinedStr):
        parts = [v.value for v in node.values if isinstance(v, ast.Constant)]
        text = next((p for p in parts if p.strip(" :;,.()'\"")), "")
    else:
        return None  # a rule passed on from another error (exc.rule): listed where it is made
    text = text.strip(" :;,.(")
    return text or None


def rules_in_code() -> dict[str, str]:
    """First literal fragment of every rule -> where it is raised (file:line)."""
    found: dict[str, str] = {}
    for path in sorted((ROOT / "segway_mj").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name not in RULE_ARG:
                continue
            index = RULE_ARG[name]
            arg = node.args[index] if len(node.args) > index else None
            arg = next((k.value for k in node.keywords if k.arg == "rule"), arg)
            fragment = _first_fragment(arg) if arg is not None else None
            if fragment:
                found.setdefault(fragment, f"{path.relative_to(ROOT)}:{node.lineno}")
    return found


def test_the_code_raises_rules_this_test_can_see() -> None:
    rules = rules_in_code()
    assert len(rules) > 40, rules  # the parser found the errors (guards this test itself)
    assert "unknown key (known" in rules
    assert "is not a directory" in " ".join(rules) or "cannot write there" in rules


def test_every_error_rule_is_in_docs_errors_md() -> None:
    doc = DOC.read_text(encoding="utf-8")
    missing = {rule: where for rule, where in rules_in_code().items() if rule not in doc}
    assert not missing, "add these to docs/errors.md:\n" + "\n".join(
        f"  {where}: {rule!r}" for rule, where in sorted(missing.items(), key=lambda x: x[1])
    )
