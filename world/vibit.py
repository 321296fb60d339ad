"""The lockstep engine's ViBIT rules, bytes and per-frame loss (opt-in: ``advance(..., dx)``).

Without ``dx`` the engine runs the paper's path unchanged. With a rule's state it also runs the
sender's rule, counts the bytes of messages (world/vibit_bytes.py) and loses messages per radio
frame (world/vibit_loss.py). One module and one state type per rule:

* 'full' (world/vibit_full.py, :class:`FullState`): the whole window, as the paper's path;
* 'delta' (world/vibit_delta.py, :class:`DeltaState`): the cells that are new (agent/vibit_delta.py);
* 'sync' (world/vibit_sync.py, :class:`SyncState`): a delta kept exact by acknowledgements (agent/vibit_sync.py).

:func:`send`, :func:`count_bytes` and :func:`receive` pick the rule's kernel from the state's type
when numba compiles the caller (``overload``), so each rule's engine is compiled for that rule
alone, with no branch on a rule code; called from Python they dispatch the same way. The
diagnosis of 'delta' and 'sync' (opt-in) is world/vibit_diagnosis.py.
"""

from __future__ import annotations

from pherocom.agent.jit import overload

from pherocom.agent.vibit_rule import DEFAULT_REPEAT
from pherocom.transport.wire_header import SIGNED_EXTRA_BYTES
from pherocom.transport.wire_quant import PSI_MIN

from . import vibit_delta, vibit_full, vibit_sync
from .vibit_bytes import T_BYTES, T_COUNTED, T_FRAMES, T_FULL, T_LOST, T_SQ, new_wire
from .vibit_delta import DeltaState
from .vibit_diagnosis import new_diagnosis
from .vibit_full import FullState
from .vibit_sync import SyncState

RULES = {FullState: vibit_full, DeltaState: vibit_delta, SyncState: vibit_sync}


def new_rule_state(n: int, shape: tuple[int, int], radius: int, variant: str, period: int, gap: int,
                   qbits: int, bytes_every: int, loss: float, seed: int, signed: bool = True,
                   psi_min: float = PSI_MIN, repeat: int = DEFAULT_REPEAT, diagnose: bool = False,
                   catch: bool = True, enter: bool = True, quiet: bool = True) -> FullState | DeltaState | SyncState:
    """The state of rule ``variant`` ('full', 'delta' or 'sync') before the first step; ``diagnose``
    also counts, per receiver, what a full window would have added to a delta ('delta', 'sync');
    ``catch`` / ``enter`` / ``quiet`` = False turn the catch-up / the entering cells / the silence
    of a robot alone off ('delta' ablations: agent/vibit_delta.py; with repeat 1, period 20 and all three
    off, the rule of before them)."""
    h, w = shape
    side = min(2 * radius + 1, max(h, w))
    wire = new_wire(n, side, qbits, bytes_every, loss, seed, signed)
    if variant == "full":
        return vibit_full.new_full_state(wire)
    if max(h, w) > vibit_delta.PACK_MAX:
        raise ValueError(f"maps of at most {vibit_delta.PACK_MAX} rows and columns (cells are packed y << 16 | x), "
                         f"got {shape}")
    diag = new_diagnosis(n, diagnose)
    if variant == "sync":
        return vibit_sync.new_sync_state(wire, diag, n, shape, side, psi_min)
    if variant == "delta":
        return vibit_delta.new_delta_state(wire, diag, n, shape, side, period, gap, psi_min, repeat, catch, enter, quiet)
    raise ValueError(f"unknown ViBIT variant {variant!r}")


def vibit_totals(dx, disseminations: int) -> dict:
    """One run's ViBIT figures: bytes per dissemination (unsigned, and signed: +65 a frame) over
    the counted disseminations, frames per message, full windows and receptions lost (and the
    diagnosis, when the rule kept one)."""
    t = dx.wire.tot.sum(axis=0)
    k = int(t[T_COUNTED])
    bpd = float(t[T_BYTES]) / k if k else None
    diag = getattr(dx, "diag", None)
    return {"counted": k, "bytes": int(t[T_BYTES]), "bytes_sq": int(t[T_SQ]), "bytes_per_dissemination_unsigned": bpd,
            "bytes_per_dissemination": bpd + SIGNED_EXTRA_BYTES if k else None,
            "frames_per_dissemination": float(t[T_FRAMES]) / k if k else None,
            "full_fraction": float(t[T_FULL]) / disseminations if disseminations else None,
            "lost_receptions": int(t[T_LOST]),
            **({"diagnosis": diag.dg.sum(axis=0).tolist()} if diag is not None and diag.last.shape[0] else {})}


def _rule(dx_type):
    """The rule module of a numba state type (a NamedTuple type), or None for another type."""
    return RULES.get(getattr(dx_type, "instance_class", None))


def send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v):
    """Dissemination number ``c`` of robot i at step t (after its counter moved on); ``r_v``: the
    radius of its deposit this turn."""
    return RULES[type(dx)].send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v)


def count_bytes(dx, i, c, S, scale, free, y, x, y0, x0, hh, ww):
    """The bytes of robot i's message ``c`` (just sent), if it is one of the sampled ones."""
    return RULES[type(dx)].count_bytes(dx, i, c, S, scale, free, y, x, y0, x0, hh, ww)


def receive(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl, y, x):
    """Receiver i (on cell (y, x)) takes sender j's latest message (counter c) that the aggregation
    rule accepted: per-frame loss, the radio model ``rl`` (world/radio_link.py; None: the disc), the
    rule's merge. Returns the cells merged, or -1 when the message was lost."""
    return RULES[type(dx)].receive(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl, y, x)


@overload(send, inline="always")
def _send(dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v):
    rule = _rule(dx)
    if rule is not None:
        f = rule.send
        return lambda dx, i, c, t, S, scale, free, y, x, y0, x0, hh, ww, r_v: f(dx, i, c, t, S, scale, free, y, x,
                                                                                 y0, x0, hh, ww, r_v)


@overload(count_bytes, inline="always")
def _count_bytes(dx, i, c, S, scale, free, y, x, y0, x0, hh, ww):
    rule = _rule(dx)
    if rule is not None:
        f = rule.count_bytes
        return lambda dx, i, c, S, scale, free, y, x, y0, x0, hh, ww: f(dx, i, c, S, scale, free, y, x, y0, x0, hh, ww)


@overload(receive, inline="always")
def _receive(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl, y, x):
    rule = _rule(dx)
    if rule is not None:
        f = rule.receive
        return (lambda dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl, y, x:
                f(dx, i, j, c, t, S, scale, Sj, scale_j, free, my, mx, y0, x0, hh, ww, psi_min, rl, y, x))
