"""How a command's failure reaches the user: an error of bad input (a scenario, a controller,
a log, a viewer) or an output that cannot be written is one line on stderr and exit 2."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from segway_mj.cli.common import EXIT_BAD_INPUT, EXIT_OK, one_line
from segway_mj.controllers.base import ControllerLoadError
from segway_mj.errors import ControllerError, LogError, RerunUnavailable
from segway_mj.scenario import ScenarioError


def handled(handler: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """``handler(args)``'s exit code, or 2 with one error line for what it refused."""
    try:
        return handler(args)
    except (ScenarioError, ControllerLoadError, LogError, RerunUnavailable) as exc:
        # RerunUnavailable: a viewer that went away between the check and the run.
        print(f"segway-mj: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ControllerError as exc:
        kept = f" (the log up to then is finished in {exc.log})" if exc.log else ""
        print(f"segway-mj: error: {one_line(f'controller: {exc}{kept}')}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # `segway-mj list | head`: the reader left, nothing went wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:  # an output that could not be written (a full disk, ...)
        where = f"{exc.filename}: " if exc.filename else ""
        line = one_line(f"{where}cannot write: {exc.strerror or exc}")
        print(f"segway-mj: error: {line}", file=sys.stderr)
        return EXIT_BAD_INPUT
