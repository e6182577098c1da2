"""``python -m segway_mj.cli``: the ``segway-mj`` command line."""

from __future__ import annotations

import sys

from segway_mj.cli.app import main

if __name__ == "__main__":
    sys.exit(main())
