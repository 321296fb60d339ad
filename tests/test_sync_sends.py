"""Each 'sync' send of the lockstep kernel (world/vibit_sync.py, which visits only the cells that can
change or be carried) against the robot process's rule (agent.vibit_sync.mark_sync, a scan of the
whole window) on the same inputs: the kernel is advanced one step at a time and every message it
sent is rebuilt by the rule from the sender's state before that step, cell for cell. A crowd (old
bases, many raised cells, whole windows), and a team whose robots fail and join."""

import numpy as np

from pherocom.agent.vibit_rule import VibitRule
from pherocom.agent.vibit_sync import SYNC_NEAR, mark_sync, sync_excl, whole
from pherocom.world import aot_kernels
from pherocom.world.mass import MassConfig
from pherocom.world.mass_run import lockstep_setup


def _sends_as_the_rule(cfg: MassConfig, seed: int) -> tuple[int, int, int]:
    """Advance cfg's run step by step; every message sent in a step must carry exactly the cells
    (and have the base, echo flag and kind) that mark_sync gives from the sender's state before
    it. Returns (deltas, whole windows, cells the deltas carried)."""
    trails = np.zeros((0, cfg.n_robots, 2), np.int16)
    st, dx, _, args = lockstep_setup(cfg, seed, trails)
    advance = aot_kernels.advance_for(args(cfg.n_steps))
    n, (h, w) = cfg.n_robots, st.S.shape[1:]
    inwin = np.zeros((n, h, w), np.int64)  # the rule's grid, which the kernel does not keep
    deltas = fulls = carried = 0
    for t in range(cfg.n_steps):
        P, rose, pscale = dx.P.copy(), dx.rose.astype(np.int64), dx.pscale.copy()
        lastfull, prevwin, counter = dx.lastfull.copy(), dx.prevwin.copy(), st.counter.copy()
        advance(*args(t + 1))
        for i in np.flatnonzero(st.counter > counter):  # sent (a robot that fails stops at 0)
            c = int(st.counter[i])
            near = np.array([k for k in range(n) if k != i and t - dx.heard[i, k] <= SYNC_NEAR], np.int64)
            ph, ps = dx.peer_heard[i, near].copy(), dx.peer_step[i, near].copy()
            base, q, second = sync_excl(c, ph, ps, lastfull[i])
            y0, x0, hh, ww = (int(v) for v in dx.prevwin[i])
            present, echo = np.empty((hh, ww), np.bool_), np.zeros(1, np.int64)
            m = mark_sync(st.S[i], P[i], rose[i], inwin[i], c, base, st.scales[i, 0], pscale[i], y0, x0, hh, ww,
                          present, prevwin[i], dx.src[i].astype(np.int64), dx.srcval[i], near[q] if q >= 0 else -1, second, echo)
            np.testing.assert_array_equal(dx.P[i], P[i])
            np.testing.assert_array_equal(dx.rose[i], rose[i])
            assert bool(dx.full[i]) == whole(m, hh * ww), (t, i, c)
            if dx.full[i]:
                fulls += 1
                continue
            ys, xs = np.nonzero(present)
            sent = np.sort(dx.carried[i, :dx.ncarried[i]])
            np.testing.assert_array_equal(sent, np.sort(((ys + y0) << 16) | (xs + x0)), err_msg=f"step {t} robot {i}")
            assert (dx.base[i], bool(dx.echo[i])) == (base, echo[0] > 0), (t, i, c)
            deltas += 1
            carried += m
    return deltas, fulls, carried


def test_each_send_of_a_crowd_is_the_rules():
    """Ten robots on E1 with r_t 5: bases reach back over many sends, windows overlap a lot."""
    cfg = MassConfig.of(env="E1", robots=10, strategies="552", radius=5, steps=300, vibit=VibitRule("sync"))
    deltas, fulls, carried = _sends_as_the_rule(cfg, 3)
    assert deltas > 1000 and fulls > 50 and carried > 5 * deltas  # deltas that carry cells, and whole windows


def test_each_send_is_the_rules_while_robots_fail_and_join():
    """Robots that fail stop sending and leave their neighbours' acks; joiners start at counter 1."""
    cfg = MassConfig.of(env="E1", robots=8, strategies="552", radius=5, steps=300, fail=((3, 100),),
                        join=((3, 150),), frame_loss=0.1, vibit=VibitRule("sync"))
    deltas, fulls, carried = _sends_as_the_rule(cfg, 4)
    assert deltas > 500 and fulls > 30 and carried > 3 * deltas
