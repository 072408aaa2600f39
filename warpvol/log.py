"""Quiet by default, details on request: the one place warpvol decides what Warp may print.

PyVista prints nothing when it renders; neither does warpvol. On ``import warpvol``
:func:`quiet_warp` lowers Warp's log level from its default (INFO: a start-up banner and a
"Module … load … took … ms" line per kernel module) to WARNING, unless the level was already
changed before the import (a user's explicit choice is kept). :func:`init_warp` starts the
Warp runtime the first time warpvol needs it, with the CUDA-driver warning that Warp's native
library writes to stderr on a machine without a GPU moved to this module's logger: a CPU
machine is a supported set-up, not something to warn about. Anything else Warp's start-up
writes still reaches stderr.

Details go to ``logging.getLogger("warpvol")`` (no handler of its own beyond a NullHandler,
as a library should): the transfer function chosen and why, the device, skip-map rebuild
times, Warp's start-up lines. ``warpvol … --verbose`` (or :func:`verbose`) shows them on
stderr together with Warp's own banner and module lines.
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
import threading

logger = logging.getLogger("warpvol")
logger.addHandler(logging.NullHandler())

#: Lines Warp's native start-up prints that are not a problem here; they go to the logger.
_EXPECTED = ("Warp CUDA warning: Could not find or load the NVIDIA CUDA driver",)

_lock = threading.Lock()
_started = False


def quiet_warp() -> None:
    """Warp's log level to WARNING when it is still Warp's default (INFO)."""
    import warp as wp  # noqa: PLC0415

    if wp.config.log_level == wp.LOG_INFO:
        wp.config.log_level = wp.LOG_WARNING


def _runtime_started() -> bool:
    try:
        from warp._src import context  # noqa: PLC0415
    except ImportError:  # another Warp layout: let wp.init() be called (it is idempotent)
        return False
    return getattr(context, "runtime", None) is not None


def init_warp() -> None:
    """``wp.init()``, with the expected CUDA-driver warning sent to the logger instead of stderr.

    Called before warpvol's first Warp call; cheap after the first time. When the runtime is
    already running (the caller used Warp first), there is nothing left to do.
    """
    global _started
    if _started:
        return
    import warp as wp  # noqa: PLC0415

    with _lock:
        if _started:
            return
        if _runtime_started():
            _started = True
            return
        try:
            _capture_stderr(wp.init)
        finally:
            _started = True


def _capture_stderr(fn) -> None:
    """Run ``fn`` with file descriptor 2 (where native code writes) sent to a temporary file, then
    pass on what was written there: the expected lines to the logger, the rest to stderr (also
    when ``fn`` raises, so no error message of Warp's is lost)."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no usable fd 2 (some embedded interpreters): run as is
        fn()
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            os.dup2(tmp.fileno(), 2)
            fn()
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            for line in tmp.read().decode("utf-8", "replace").splitlines():
                if line.startswith(_EXPECTED):
                    logger.debug("Warp: %s", line)
                elif line.strip():
                    print(line, file=sys.stderr)


def verbose(on: bool = True) -> None:
    """Show warpvol's details (DEBUG) on stderr, and Warp's banner and module lines (INFO)."""
    import warp as wp  # noqa: PLC0415

    if not on:
        return
    if not any(getattr(h, "_warpvol", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("warpvol: %(message)s"))
        handler._warpvol = True
        logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    wp.config.log_level = wp.LOG_INFO
