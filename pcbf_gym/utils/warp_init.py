"""Warp's runtime, started quietly: no banner, no per-module load lines, unless asked.

Warp prints a start-up banner (version, devices, kernel cache), a line per compiled or
loaded kernel module ("Module ... load on device 'cpu' took ...") and, from its native
library, "Could not find or load the NVIDIA CUDA driver" on every machine without a
GPU. :func:`init_warp` lowers Warp's log level to warnings before its runtime starts
and hands the native start-up messages to :mod:`logging` (logger
``pcbf_gym.utils.warp_init``: errors at WARNING, the rest at DEBUG). Warp's own
warnings and errors still show.

Set ``PCBF_GYM_WARP_VERBOSE=1`` in the environment to keep all of Warp's output (for
debugging kernel compilation or device selection).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
from collections.abc import Iterator

import warp as wp

__all__ = ["MODULE_OPTIONS", "VERBOSE_ENV", "forward_only", "init_warp"]

#: Environment variable that, set to ``1``, keeps Warp's banner and module load lines.
VERBOSE_ENV = "PCBF_GYM_WARP_VERBOSE"

#: Warp options of every kernel module of the package. No kernel here is differentiated
#: (no ``wp.Tape``, no adjoint launch), and Warp would otherwise generate and compile a
#: backward pass for each: for the hold check's module, most of a fresh CUDA build.
MODULE_OPTIONS = {"enable_backward": False}

_log = logging.getLogger(__name__)
_started = False


def init_warp() -> None:
    """Start Warp's runtime once, quietly unless ``PCBF_GYM_WARP_VERBOSE=1``.

    Call it before any Warp use; later calls return at once. The log level applies to
    the whole process (``wp.config.log_level``), as Warp's configuration does.
    """
    global _started
    if _started:
        return
    if os.environ.get(VERBOSE_ENV, "") == "1":
        wp.init()
    else:
        wp.config.log_level = wp.LOG_WARNING
        with _native_stderr_to_log():
            wp.init()
    _started = True


def forward_only(module: str) -> None:
    """Give the Warp module ``module`` (a kernel module's ``__name__``) :data:`MODULE_OPTIONS`.

    Per module rather than through ``wp.config``: a user's own differentiable Warp code
    in the same process keeps its backward passes.
    """
    wp.set_module_options(MODULE_OPTIONS, module=module)


@contextlib.contextmanager
def _native_stderr_to_log() -> Iterator[None]:
    """Route what native code writes to file descriptor 2 into :mod:`logging`.

    Warp's library reports a missing CUDA driver with ``fprintf(stderr, ...)``, which
    no Python setting reaches; the descriptor is pointed at a temporary file meanwhile.
    """
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable descriptor 2: nothing to redirect
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            for line in tmp.read().decode(errors="replace").splitlines():
                if line.strip():
                    level = logging.WARNING if "error" in line.lower() else logging.DEBUG
                    _log.log(level, "%s", line.strip())
