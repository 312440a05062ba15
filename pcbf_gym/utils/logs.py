"""Logging set-up for the command-line scripts.

The library reports through :mod:`logging` (one logger per module, under ``pcbf_gym``
and ``agents``) and configures nothing; a script's ``main`` calls
:func:`configure_logging` so that those reports reach the console (stderr), while the
script's own results (tables, JSON) stay on stdout.
"""

from __future__ import annotations

import logging
import sys

from pcbf_gym.utils.checks import ConfigError, one_of

__all__ = ["FORMAT", "LIBRARY_LOGGERS", "USER_ERRORS", "configure_logging", "user_error"]

USER_ERRORS = (ConfigError, FileNotFoundError)
"""What a command-line user can fix (a bad setting, a missing file): reported, not traced."""

#: Record layout on the console: ``INFO pcbf_gym.rl.callbacks: [safety] t=2048 ...``.
FORMAT = "%(levelname)s %(name)s: %(message)s"
#: The loggers that :func:`configure_logging` opens to ``level``.
LIBRARY_LOGGERS = ("pcbf_gym", "agents")
_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


def configure_logging(level: str = "INFO") -> None:
    """Show the library's records of ``level`` and above on stderr.

    Other packages' loggers stay at WARNING, so their chatter does not mix in. Calling
    it again only changes the level (the handler is installed once).

    Args:
        level: ``"DEBUG"``, ``"INFO"``, ``"WARNING"`` or ``"ERROR"``.
    """
    one_of("level", level, _LEVELS)
    logging.basicConfig(level=logging.WARNING, format=FORMAT)
    for name in LIBRARY_LOGGERS:
        logging.getLogger(name).setLevel(level)


def user_error(err: BaseException) -> int:
    """Print one of :data:`USER_ERRORS` as ``error: ...`` on stderr; the exit code, 2."""
    print(f"error: {err}", file=sys.stderr)
    return 2
