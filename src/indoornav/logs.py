"""Logging for stage jobs: one log file per job (the rule's ``log:``), progress lines included.

Every adapter in ``workflow/scripts`` calls :func:`setup_logging` first. It also installs an
exception hook, so an exception that ends the job is written to the job's log file (its type
and message at ERROR, the traceback at DEBUG) before the process exits non-zero; Snakemake's
"check log file(s) for error details" then finds the error there. The terminal still gets
the traceback. ``INDOORNAV_LOG_LEVEL=DEBUG`` puts the tracebacks in the log files too.
"""

from __future__ import annotations

import logging
import os
import sys
import traceback
import warnings
from pathlib import Path

_PREVIOUS_HOOK = None


def log_uncaught(exc_type, exc, tb) -> None:
    """``sys.excepthook``: the exception into indoornav's log handlers, then the previous hook."""
    if not issubclass(exc_type, KeyboardInterrupt):
        lg = logging.getLogger("indoornav.job")
        lg.error("job failed: %s: %s", exc_type.__name__, exc)
        lg.debug("traceback:\n%s", "".join(traceback.format_exception(exc_type, exc, tb)).rstrip())
        for h in logging.getLogger("indoornav").handlers:
            h.flush()
    (_PREVIOUS_HOOK or sys.__excepthook__)(exc_type, exc, tb)


def _level(level: int | None) -> int:
    if level is not None:
        return level
    value = getattr(logging, os.environ.get("INDOORNAV_LOG_LEVEL", "INFO").upper(), None)
    return value if isinstance(value, int) else logging.INFO


def setup_logging(log_path: str | None = None, level: int | None = None) -> logging.Logger:
    """Send indoornav's log records (and Python warnings) to ``log_path`` and to stderr, and log
    an exception that ends the process there (:func:`log_uncaught`)."""
    global _PREVIOUS_HOOK
    root = logging.getLogger("indoornav")
    root.setLevel(_level(level))
    for h in list(root.handlers):
        root.removeHandler(h)
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%Y-%m-%d %H:%M:%S")
    if log_path:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(log_path, mode="w")
        fh.setFormatter(fmt)
        root.addHandler(fh)
    sh = logging.StreamHandler(sys.stderr)
    sh.setFormatter(fmt)
    root.addHandler(sh)
    root.propagate = False
    logging.captureWarnings(True)
    wlog = logging.getLogger("py.warnings")
    for h in root.handlers:
        wlog.addHandler(h)
    warnings.simplefilter("default")
    if sys.excepthook is not log_uncaught:
        _PREVIOUS_HOOK = sys.excepthook
        sys.excepthook = log_uncaught
    return root
