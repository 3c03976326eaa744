"""Logging for stage jobs: one log file per job (the rule's ``log:``), progress lines included."""

from __future__ import annotations

import logging
import sys
import warnings
from pathlib import Path


def setup_logging(log_path: str | None = None, level: int = logging.INFO) -> logging.Logger:
    """Send indoornav's log records (and Python warnings) to ``log_path`` and to stderr."""
    root = logging.getLogger("indoornav")
    root.setLevel(level)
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
    return root
