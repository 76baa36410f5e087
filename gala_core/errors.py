"""User-facing errors.

Every error a user can cause with bad input (a wrong path, a malformed file, an unknown
option) is raised as a :class:`GalaError` whose message names the file and the problem. The
CLI and the stage entry points print that message and exit with status 2 instead of a
traceback from inside a library.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable


class GalaError(Exception):
    """An error caused by input or configuration, with a message meant for the user."""

    def __init__(self, message: str, *, path: str | None = None):
        self.path = str(path) if path is not None else None
        super().__init__(f"{self.path}: {message}" if self.path else message)
        self.reason = message


class ConfigError(GalaError):
    """A parameter in params.yaml / conf/ is missing or has an invalid value."""


class DatasetError(GalaError):
    """The dataset root is missing, empty, or laid out in a way no adapter reads."""


class BddlError(GalaError):
    """A BDDL problem that cannot be parsed or repaired unambiguously."""


def run_guarded(fn: Callable[[], object]) -> int:
    """Run ``fn``; turn a GalaError into a one-line message and exit status 2."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        fn()
    except GalaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0
