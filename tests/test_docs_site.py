"""The documentation site builds: ``mkdocs build --strict`` (a broken link or anchor, a page
left out of the nav, a docstring mkdocstrings cannot render: any warning fails it).

Marked ``docs`` (about 10-30 s): ``pytest -m "not docs"`` leaves it out.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = [pytest.mark.docs, pytest.mark.xdist_group("docs-site")]


def test_the_site_builds_strictly_with_its_nav_and_api_reference(tmp_path):
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    log = done.stdout + done.stderr
    assert done.returncode == 0, log
    assert not re.search(r"^WARNING", log, flags=re.M), log
    home = (site / "index.html").read_text(encoding="utf-8")
    assert "A MuJoCo testbed for Segway balancing controllers" in home  # README.md
    for page in ("commands", "scenario-format", "laws", "world", "public-api", "reference"):
        assert f'href="{page}/"' in home, page  # in the nav
    assert (site / "model" / "index.html").exists()  # models/README.md
    reference = (site / "reference" / "index.html").read_text(encoding="utf-8")
    for name in (
        "segway_mj.api.run",
        "segway_mj.api.load",
        "segway_mj.envs",
        "segway_mj.Controller",
    ):
        assert f'id="{name}"' in reference, name
