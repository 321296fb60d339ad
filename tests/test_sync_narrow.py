"""The 'sync' rule's per-cell grids are narrow (world/vibit_sync.py: int16 robot ids, int32 counters):
a team or a run beyond them is refused, never wrapped into wrong results."""

import pytest

from pherocom.world import vibit
from pherocom.world.vibit_sync import SRC_MAX


def test_sync_refuses_more_robots_than_its_int16_ids():
    # refused before the (N, N) ack arrays are allocated
    with pytest.raises(ValueError, match="at most 32767 robots"):
        vibit.new_rule_state(SRC_MAX + 1, (8, 8), 2, "sync", 0, 0, 8, 1 << 62, 0.0, 1)

