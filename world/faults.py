"""Faults in the lockstep engine: link loss (Bernoulli, Gilbert-Elliott), latency, robots that fail
or join at a step. Opt-in: a run without faults carries empty arrays and runs the kernel's default
path bit for bit (tests/test_mass_scale.py).

They mean what the swarm's ``--loss``/``--latency``/``--kill``/``--add`` mean, in steps instead of
seconds:

* **Loss** (transport.loss specs: ``P`` or ``ge:P_GB,P_BG[,LOSS_G,LOSS_B]``). As in the swarm's
  Receiver, a message meets the loss draw once per receiver, when it is in range and fresh; a lost
  message is not accepted later either (the swarm hears each publication once). The lockstep
  channel offers a message to a receiver at most twice (world/lockstep.py); the second offer of one
  that was in range at the first is stale whether it was accepted or lost, so freshness stays exact
  with no n x n table. Draws are a hash of (run seed, sender, counter, receiver): independent of the
  order senders are visited in (scan or buckets give the same run) and of the model's own RNG
  stream. Gilbert-Elliott keeps one good/bad chain per link (receiver, sender), n x n booleans only
  when enabled, stepped once per draw and started from its stationary distribution. (The swarm
  keeps one chain per receiver for all its senders: same loss rate and burst length in messages
  of a link, bursts there also span senders.)
* **Latency** ``L`` steps: a receiver sees every sender's channel as it was ``L`` global steps ago
  (a ring of L + 1 window snapshots per robot, only when L > 0; such runs scan every sender).
  The range test uses the cell the delayed message states, as the model's filter does.
* **Fail** ``N@K``: the N highest-numbered robots present at step K stop for good from step K on:
  no turn, no deposit, no message, no cellsteps, no room visits. Its latest message leaves the
  channel at once (the swarm kills the process; what was delivered is not offered again), messages
  still delayed by latency arrive when due (they are in flight).
* **Join** ``N@K``: N more robots (the next ids) are absent until step K (not on the map, not
  sending), then start with a fresh map on the first cell of the run's spread of start cells
  (world.maps.spread_starts over every robot of the run) that no robot started on, as the swarm's
  world places an added robot.

>>> parse_event("4@20000", "--fail")
(4, 20000)
>>> loss_tag("0.50"), loss_tag("0"), loss_tag("ge:0.01,0.1")
('0.5', '', 'ge:0.01,0.1,0,1')
>>> tag("0.5", 2, ((4, 20000),), ())
'loss0.5_lat2_fail4@20000'
>>> fail_at, join_at = schedule(3, ((1, 50),), ((2, 20),), 100)
>>> fail_at.tolist(), join_at.tolist()   # robot 4 (the highest present at 50) fails
([100, 100, 100, 100, 50], [0, 0, 0, 20, 20])
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pherocom.agent.jit import njit

from pherocom.agent.errors import UsageError
from pherocom.agent.pheromone import snapshot
from pherocom.agent.rng import hash_uniform, make_state
from pherocom.transport.loss import Bernoulli, GilbertElliott, parse_loss

NONE, BERNOULLI, GE = 0, 1, 2  # loss modes (FaultState.opt[0])
LOSS_STREAM = 0x10557  # the hash key's stream, apart from the model's generator
MAX_LATENCY = 10_000  # steps
RING_MAX_BYTES = 2 << 30  # latency snapshots per run


# ---------------------------------------------------------------------------
# specs (pure Python)
# ---------------------------------------------------------------------------
def loss_tag(spec: str | None, flag: str = "--loss") -> str:
    """The canonical text of a loss spec ('' = none); UsageError names a bad one."""
    try:
        m = parse_loss(spec)
    except ValueError as e:
        raise UsageError(f"{flag}: {e}") from None
    if isinstance(m, Bernoulli):
        return f"{m.p:g}"
    if isinstance(m, GilbertElliott):
        return "ge:" + ",".join(f"{v:g}" for v in (m.p_gb, m.p_bg, m.loss_good, m.loss_bad))
    return ""


def mean_loss(spec: str) -> float:
    """The long-run share of messages a loss spec drops."""
    return parse_loss(spec).mean_loss


def parse_event(text: str, flag: str) -> tuple[int, int]:
    """'N@STEP' -> (N, STEP), N >= 1 robots, STEP >= 1."""
    n, sep, k = str(text).strip().partition("@")
    if not sep or not n.strip().isdigit() or not k.strip().isdigit():
        raise UsageError(f"{flag} {text!r}: expected N@STEP (N robots at global step STEP), e.g. 4@20000")
    n_, k_ = int(n), int(k)
    if n_ < 1 or k_ < 1:
        raise UsageError(f"{flag} {text!r}: N and STEP must be >= 1")
    return n_, k_


def tag(loss: str, latency: int, fail: tuple, join: tuple) -> str:
    """The faults as one key part ('' without faults): loss0.5_lat2_fail4@20000_join2@100."""
    parts = [f"loss{loss}"] if loss else []
    if latency:
        parts.append(f"lat{latency}")
    parts += [f"fail{n}@{k}" for n, k in fail] + [f"join{n}@{k}" for n, k in join]
    return "_".join(parts)


def schedule(n_start: int, fail: tuple, join: tuple, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Per robot of the run (n_start + joined): the step it fails at (``steps`` = never) and the
    step it joins at (0 = from the start). Events apply in step order, joins before failures of
    the same step; a failure takes the highest ids present."""
    total = n_start + sum(n for n, _ in join)
    fail_at = np.full(total, steps, np.int64)
    join_at = np.zeros(total, np.int64)
    nxt = n_start
    for n, k in sorted(join, key=lambda e: e[1]):
        join_at[nxt:nxt + n] = k
        nxt += n
    for n, k in sorted(fail, key=lambda e: e[1]):
        present = [r for r in range(total) if join_at[r] <= k and fail_at[r] > k]
        if len(present) < n:
            raise UsageError(f"--fail {n}@{k}: only {len(present)} robots are present at step {k}")
        fail_at[present[-n:]] = k
    return fail_at, join_at


def check(loss: str, latency: int, fail: tuple, join: tuple, steps: int, n_start: int) -> None:
    """UsageError for faults that cannot happen in a run of ``steps`` steps."""
    loss_tag(loss)
    if not isinstance(latency, int) or not 0 <= latency <= MAX_LATENCY:
        raise UsageError(f"--latency must be 0..{MAX_LATENCY} steps, got {latency}")
    for flag, events in (("--fail", fail), ("--join", join)):
        for n, k in events:
            if k >= steps:
                raise UsageError(f"{flag} {n}@{k} is at or after the end of the run ({steps} steps): "
                                 "it would never happen")
    schedule(n_start, fail, join, steps)


def active_robot_steps(fail_at: np.ndarray, join_at: np.ndarray, steps: int) -> int:
    """Robot-steps the robots of a run take (every one without faults)."""
    return int(np.clip(np.minimum(fail_at, steps) - join_at, 0, None).sum())


# ---------------------------------------------------------------------------
# the kernel's state
# ---------------------------------------------------------------------------
class FaultState(NamedTuple):
    """A run's fault state (a field of world.lockstep.LockstepState); empty arrays = no faults."""

    opt: np.ndarray  # int64 [loss mode, latency L, next event]
    lp: np.ndarray  # float64 [p] (Bernoulli) or [p_gb, p_bg, loss_good, loss_bad]
    key: np.ndarray  # uint64[1]: the loss hash key (from the run seed)
    ge_bad: np.ndarray  # (N, N) bool: link (receiver, sender) in the bad state; (0, 0) unless GE
    active: np.ndarray  # (N,) bool: takes turns now
    ev_step: np.ndarray  # (E,) int64 event steps, sorted
    ev_robot: np.ndarray  # (E,) robot of each event
    ev_on: np.ndarray  # (E,) bool: join (True) or fail (False)
    ring_c: np.ndarray  # (N, L + 1) counter of the message sent at step s (slot s % (L + 1)), 0 = none
    ring_yx: np.ndarray  # (N, L + 1, 2) its cell (y, x)
    ring_v: np.ndarray  # (N, L + 1, WH, WW) its window's concentrations (floored)
    own_c: np.ndarray  # (N,) with latency: each robot's own counter (the state's counter is what others see)
    own_pos: np.ndarray  # (N, 2) with latency: each robot's own latest cell (the state's msg_pos: others' view)
    lost: np.ndarray  # (N,) messages each receiver lost


def _state(n: int, mode: int, lp, key: int, ge_n: int, latency: int, win: tuple[int, int],
           events: list[tuple[int, int, bool]], active: np.ndarray) -> FaultState:
    ring = n if latency else 0
    ev = sorted(events)
    return FaultState(
        np.array([mode, latency, 0], np.int64), np.array(lp, np.float64), np.array([key], np.uint64),
        np.zeros((ge_n, ge_n), np.bool_), active,
        np.array([e[0] for e in ev], np.int64), np.array([e[1] for e in ev], np.int64),
        np.array([e[2] for e in ev], np.bool_),
        np.zeros((ring, latency + 1 if ring else 0), np.int64), np.zeros((ring, latency + 1 if ring else 0, 2), np.int64),
        np.zeros((ring, latency + 1 if ring else 0, *(win if ring else (0, 0))), np.float64),
        np.zeros(ring, np.int64), _own_pos(active, ring), np.zeros(n, np.int64))


def _own_pos(active: np.ndarray, ring: int) -> np.ndarray:
    out = np.zeros((ring, 2), np.int64)
    out[~active[:ring]] = -(1 << 40)  # a robot that joins later stated no cell before: nothing is stale for it
    return out


def no_faults(n: int) -> FaultState:
    """The default: every robot active from the start, no loss, no latency."""
    return _state(n, NONE, [0.0, 0.0, 0.0, 0.0], 0, 0, 0, (0, 0), [], np.ones(n, np.bool_))


def ring_bytes(n: int, latency: int, radius: int, shape: tuple[int, int]) -> int:
    if not latency:
        return 0
    wh, ww = min(shape[0], 2 * radius + 1), min(shape[1], 2 * radius + 1)
    return n * (latency + 1) * (wh * ww * 8 + 24)


def new_faults(loss: str, latency: int, fail_at: np.ndarray, join_at: np.ndarray, steps: int, seed: int,
               radius: int, shape: tuple[int, int]) -> FaultState:
    """A run's fault state: ``fail_at``/``join_at`` from :func:`schedule`, ``radius`` the kernel's."""
    n = int(fail_at.size)
    key = int(make_state(seed, LOSS_STREAM)[0])
    m = parse_loss(loss)
    mode, lp = NONE, [0.0, 0.0, 0.0, 0.0]
    if isinstance(m, Bernoulli):
        mode, lp = BERNOULLI, [m.p, 0.0, 0.0, 0.0]
    elif isinstance(m, GilbertElliott):
        mode, lp = GE, [m.p_gb, m.p_bg, m.loss_good, m.loss_bad]
    events = [(int(k), r, True) for r, k in enumerate(join_at) if k > 0]
    events += [(int(k), r, False) for r, k in enumerate(fail_at) if k < steps]
    win = (min(shape[0], 2 * radius + 1), min(shape[1], 2 * radius + 1))
    fx = _state(n, mode, lp, key, n if mode == GE else 0, int(latency), win, events, join_at == 0)
    if mode == GE:
        _ge_start(fx.ge_bad, fx.key[0], m.p_bad)
    return fx


@njit(cache=True, nogil=True)
def _ge_start(ge_bad, key, p_bad):
    n = ge_bad.shape[0]
    for i in range(n):
        for j in range(n):
            ge_bad[i, j] = hash_uniform(key, j, 0, i, 2) < p_bad


# ---------------------------------------------------------------------------
# kernels (called from world.lockstep.advance)
# ---------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def lost(fx, i, j, c):
    """Does receiver ``i`` lose message ``c`` of sender ``j``? Asked once per message and receiver
    (when it is in range and fresh); counts the loss and steps the link's Gilbert-Elliott chain."""
    u = hash_uniform(fx.key[0], j, c, i, 0)
    if fx.opt[0] == BERNOULLI:
        out = u < fx.lp[0]
    else:
        bad = fx.ge_bad[i, j]
        out = u < (fx.lp[3] if bad else fx.lp[2])
        if hash_uniform(fx.key[0], j, c, i, 1) < (fx.lp[1] if bad else fx.lp[0]):
            fx.ge_bad[i, j] = not bad
    if out:
        fx.lost[i] += 1
    return out


@njit(cache=True, nogil=True)
def apply_events(fx, t, counter):
    """Joins and failures scheduled for step ``t``: a failed robot's latest message leaves the channel."""
    k = fx.opt[2]
    while k < fx.ev_step.shape[0] and fx.ev_step[k] <= t:
        r = fx.ev_robot[k]
        fx.active[r] = fx.ev_on[k]
        if not fx.ev_on[k] and fx.opt[1] == 0:  # with latency its messages in flight still arrive
            counter[r] = 0
        k += 1
    fx.opt[2] = k


@njit(cache=True, nogil=True, inline="always")
def slot(fx, t, moved):
    """Ring slot of a sender's message visible now: sent L steps before this step if the sender has
    taken its turn in this step, else L + 1 steps before (that slot is overwritten at its turn)."""
    m = fx.opt[1] + 1
    return (t + 1) % m if moved else t % m


@njit(cache=True, nogil=True)
def send_delayed(fx, i, t, y, x, counter, msg_pos, S, scale, radius, psi_min, sending):
    """Robot ``i``'s turn at step ``t`` with latency: its message from (y, x) goes into the ring
    (``sending`` False: it is absent and sends nothing), and what others see of it (``counter``,
    ``msg_pos``) becomes its message of ``latency`` steps ago."""
    m = fx.opt[1] + 1
    s = t % m
    fx.ring_c[i, s] = 0
    if sending:
        fx.own_c[i] += 1
        fx.own_pos[i, 0] = y
        fx.own_pos[i, 1] = x
        fx.ring_c[i, s] = fx.own_c[i]
        fx.ring_yx[i, s, 0] = y
        fx.ring_yx[i, s, 1] = x
        h, w = S.shape
        y0, x0 = max(0, y - radius), max(0, x - radius)
        snapshot(S, scale, y0, x0, min(h, y + radius + 1) - y0, min(w, x + radius + 1) - x0, psi_min, fx.ring_v[i, s])
    v = (t + 1) % m
    counter[i] = fx.ring_c[i, v]
    msg_pos[i, 0] = fx.ring_yx[i, v, 0]
    msg_pos[i, 1] = fx.ring_yx[i, v, 1]
