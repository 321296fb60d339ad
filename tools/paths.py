"""Output paths given on a command line: checked (and their folders made) before any work starts."""

from __future__ import annotations

from pathlib import Path

from pherocom.agent.errors import UsageError


def check_writable_file(path: str | Path, what: str) -> None:
    """UsageError unless ``path`` can be written as a file: not a folder, its folder exists or can be
    made (it is made now, as ``make_out_dir`` does for output folders) and is writable. ``what`` names
    the value in the message (e.g. ``--csv out.csv``)."""
    import os

    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{what}: is a folder; give a file name")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"{what}: cannot make its folder {p.parent}: {e.strerror}") from None
    if not os.access(p if p.exists() else p.parent, os.W_OK):
        raise UsageError(f"{what}: not writable")


def make_out_dir(path: Path) -> Path:
    """Create an output folder (and its parents); a path that cannot be one is a UsageError."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create output folder {path}: {e.strerror}") from None
    return path
