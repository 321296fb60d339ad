"""The robot's view of the world (deploy/robot_world.py) reads the same cells as the payload's
per-id tables: the robot's decisions (occupied cells) and range checks (senders' true cells)
do not depend on which one it uses. And one step's conversation with the world
(deploy/robot_step.py), without a process: arrival, silence, a restarted world, a time-out."""

import numpy as np

from pherocom.deploy.robot_world import WorldView
from pherocom.transport.protocol import Arrival, Poses


def _reference_occupied(w, shape, me):
    occ = np.zeros(shape, np.bool_)
    for table in (w.cells_by_id(), w.targets_by_id()):
        for rid, (x, y) in table.items():
            if rid != me:
                occ[y, x] = True
    return occ


def test_occupied_and_cells_match_the_per_id_tables():
    rng = np.random.default_rng(3)
    shape = (20, 30)
    view = WorldView()  # one view for every payload: its occupied map is updated in place
    for trial in range(50):
        n = int(rng.integers(0, 40))
        ids = sorted(rng.choice(500, n, replace=False).tolist())
        cells = np.stack([rng.integers(0, shape[1], n), rng.integers(0, shape[0], n)], axis=1)
        targets = np.stack([rng.integers(0, shape[1], n), rng.integers(0, shape[0], n)], axis=1)
        targets[rng.random(n) < 0.3] = -1  # robots with no motion target
        w = Arrival.decode(Arrival(trial, 0, (0, 0), 1.0, ids, cells, targets).encode())
        view.take(w)
        me = ids[0] if ids and trial % 2 else 999
        assert np.array_equal(view.occupied(shape, me), _reference_occupied(w, shape, me))
        table = w.cells_by_id()
        for rid in ids[:5] + [999]:
            assert view.cell(rid) == table.get(rid) and view.known(rid) == (rid in table)


def test_a_new_payload_replaces_the_old_one():
    view = WorldView()
    assert view.cell(0) is None and not view.occupied((4, 4), me=1).any()
    view.take(Poses(0.0, 1, False, [0, 1], np.zeros((2, 2)), [0.0, 0.0], np.array([[1, 1], [2, 2]]),
                    np.array([[-1, -1], [3, 3]])))
    assert view.cell(1) == (2, 2)
    view.take(Arrival(1, 0, (0, 0), 1.0, [1], np.array([[0, 3]]), np.array([[-1, -1]])))
    assert view.cell(1) == (0, 3) and view.cell(0) is None
    assert np.argwhere(view.occupied((4, 4), me=0)).tolist() == [[3, 0]]


# -- one step's conversation with the world (deploy/robot_step.py) ---------------------------------
class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def _sample(payload: bytes):
    from types import SimpleNamespace as NS

    return NS(payload=NS(to_bytes=lambda: payload))


def _arrival(step: int, status: int, cell: tuple[int, int]) -> bytes:
    return Arrival(step, status, cell, 1.0, [3], np.array([cell]), np.array([[-1, -1]])).encode()


def _link(**kw):
    import threading

    from pherocom.deploy.robot_step import WorldLink

    said: list[str] = []
    return WorldLink(3, _Clock(), said.append, threading.Event(), step_timeout_s=5.0, **kw), said


def test_a_step_ends_with_its_arrival_and_counts_a_blocked_one():
    from pherocom.transport.protocol import BLOCKED

    link, said = _link()
    sent: list[bytes] = []

    def wait(event, _s):  # the world answers the step's target while the robot waits
        link.on_arrival(_sample(_arrival(9, BLOCKED, (7, 7))))  # another step's: not this one
        link.on_arrival(_sample(_arrival(link.pending_step, BLOCKED, (4, 5))))
        return event.is_set()

    cell = link.step(lambda k: f"target {k}".encode(), sent.append, wait, said.append, steps=0, here=(1, 1))
    assert (cell, sent, link.world_step, link.blocked, said) == ((4, 5), [b"target 1"], 1, 1, [])
    assert link.view.cell(3) == (4, 5)


def test_a_silent_world_is_waited_for_and_a_restarted_one_is_sent_the_target_again():
    import time

    from pherocom.transport.protocol import ARRIVED

    link, said = _link()
    sent: list[bytes] = []
    turns = iter(["silent", "silent", "back", "restarted", "arrive"])

    def wait(event, _s):
        turn = next(turns)
        if turn == "silent":
            link.seen = time.monotonic() - 10.0
        elif turn in ("back", "restarted"):
            link.seen = time.monotonic()
            if turn == "restarted":
                link.restarted.set()
        else:
            link.on_arrival(_sample(_arrival(link.pending_step, ARRIVED, (2, 2))))
        return event.is_set()

    states: list[str] = []
    cell = link.step(lambda k: b"t", sent.append, wait, states.append, steps=4, here=(1, 1))
    assert cell == (2, 2) and states == ["waiting-world", "running"] and link.world_waits == 1
    assert len(sent) == 5  # first, twice while silent, once when back, once for the restarted world
    assert said == ["robot 3: lost the world; waiting", "robot 3: world is back",
                    "robot 3: the world restarted (pid None); step 4 sent again"]


def test_a_step_the_world_says_nothing_of_times_out_and_a_hand_started_robot_gives_up():
    import time

    link, _said = _link()
    link.world_timeout = 0.001  # wall seconds: the time-out also waits 3 of them

    def wait(_event, _s):  # the world is heard, but never about this step
        time.sleep(0.005)
        link.seen = time.monotonic() + 60.0  # never silent, however loaded the machine
        link.clock.t += 10.0  # robot seconds: past the 5 s step time-out
        return False

    link.step(lambda k: b"t", lambda b: None, wait, lambda s: None, steps=0, here=(1, 1))
    assert link.step_timeouts == 1 and link.pending_step == 1
    gone, said = _link(give_up_s=1.0)
    gone.seen = time.monotonic() - 5.0
    assert gone.step(lambda k: b"t", lambda b: None, lambda e, s: False, lambda s: None, steps=0, here=(1, 1)) is None
    assert gone.stop.is_set() and said == ["robot 3: no word from the world for 1 s; giving up"]
