"""Atomic writers (a temporary file and a rename: a reader, or an interrupt, never sees half a
file) and the lenient JSON reader (missing or unreadable is "nothing there")."""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


# -- atomic writers and the lenient reader ----------------------------------------------
def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``path`` via a temporary file in the same directory and a rename."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: str | Path, obj: Any, indent: int | None = 1) -> None:
    atomic_write(path, json.dumps(obj, indent=indent))


def write_npy(path: str | Path, array: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, array)
    atomic_write(path, buf.getvalue())


def write_npz(path: str | Path, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write(path, buf.getvalue())


def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    atomic_write(path, buf.getvalue())


def read_json(path: str | Path) -> Any | None:
    """The parsed file, or None if it is missing or not valid JSON."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def existing_dir(d: str | Path) -> Path:
    """``d`` as a Path; FileNotFoundError when it is no directory."""
    d = Path(d)
    if not d.is_dir():
        raise FileNotFoundError(f"run directory {d} does not exist")
    return d
