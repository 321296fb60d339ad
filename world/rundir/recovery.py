"""The world's recovery files while it runs: a checkpoint of its ground truth and a journal of
every step end since."""

from __future__ import annotations

import io
import json
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .files import WORLD_CHECKPOINT, WORLD_JOURNAL, WORLD_RECOVERY
from .atomic import atomic_write


# -- the world's recovery files: checkpoint + journal ---------------------------------------
# One record per step end the world counted, appended (one write per physics step) before the robot
# is told: ``seq`` is the world's robot-step total after it, so a replay applies exactly the records
# a checkpoint (which holds that total) does not yet contain.
JOURNAL_DTYPE = np.dtype([("seq", "<i8"), ("rid", "<i4"), ("status", "<i4"), ("step", "<i8"), ("cx", "<i4"),
                          ("cy", "<i4"), ("px", "<f8"), ("py", "<f8"), ("t", "<f8"), ("inc", "<i4")])


def write_world_checkpoint(out: Path, meta: dict, arrays: Mapping[str, np.ndarray]) -> None:
    """The world's checkpoint: ``meta`` (JSON) and its arrays, in one uncompressed npz (atomic:
    a reader, or a crash mid-write, sees the previous checkpoint or this one, never half)."""
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
    atomic_write(out / WORLD_CHECKPOINT, buf.getvalue())


def read_world_checkpoint(out: Path) -> tuple[dict, dict[str, np.ndarray]] | None:
    """(meta, arrays) of the last checkpoint, None when there is none (or it cannot be read).

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> read_world_checkpoint(d) is None
    True
    >>> write_world_checkpoint(d, {"sim_time": 2.5}, {"a": np.arange(3)})
    >>> meta, a = read_world_checkpoint(d); meta, a["a"].tolist()
    ({'sim_time': 2.5}, [0, 1, 2])
    """
    try:
        with np.load(out / WORLD_CHECKPOINT, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError):
        return None
    return (meta, arrays) if isinstance(meta, dict) else None


class WorldJournal:
    """The append-only journal of step ends since the last checkpoint (``os.write`` on an
    O_APPEND file: what was written survives a SIGKILL of the writer; a torn last record is
    ignored by :func:`read_world_journal`)."""

    def __init__(self, out: Path) -> None:
        self.fd = os.open(out / WORLD_JOURNAL, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def append(self, records: np.ndarray) -> None:
        if len(records):
            os.write(self.fd, np.ascontiguousarray(records, JOURNAL_DTYPE).tobytes())

    def reset(self) -> None:
        """After a checkpoint that holds every record so far."""
        os.ftruncate(self.fd, 0)

    def close(self) -> None:
        os.close(self.fd)


def read_world_journal(out: Path) -> np.ndarray:
    """The journal's whole records (empty when there is none).

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> j = WorldJournal(d); r = np.zeros(2, JOURNAL_DTYPE); r["seq"] = [1, 2]; j.append(r)
    >>> with open(d / WORLD_JOURNAL, "ab") as f: _ = f.write(b"torn")
    >>> read_world_journal(d)["seq"].tolist()
    [1, 2]
    >>> j.reset(); len(read_world_journal(d)); j.close()
    0
    """
    try:
        data = (out / WORLD_JOURNAL).read_bytes()
    except OSError:
        return np.zeros(0, JOURNAL_DTYPE)
    n = len(data) // JOURNAL_DTYPE.itemsize
    return np.frombuffer(data[: n * JOURNAL_DTYPE.itemsize], JOURNAL_DTYPE).copy()


def remove_world_recovery(out: Path) -> None:
    for name in WORLD_RECOVERY:
        (out / name).unlink(missing_ok=True)
