"""Command-line entry points; each turns errors into one line and an exit code (2 = usage/config)."""

from __future__ import annotations

import datetime
import sys
from pathlib import Path


def output_folder(prog: str, out: Path | None, prefix: str) -> Path | None:
    """``out``, or ``runs/<prefix>-<time>``, created; None (after one line on stderr) when it cannot be."""
    folder = out or Path("runs") / datetime.datetime.now().strftime(f"{prefix}-%Y%m%d-%H%M%S")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        print(f"{prog}: error: cannot create output folder {folder}: {err.strerror}", file=sys.stderr)
        return None
    return folder
