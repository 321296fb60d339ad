"""The lockstep 'sync' sender in a crowd (world/vibit_sync.py): many overlapping windows raise many
cells a turn and bases reach back over many sends, so the kernel scans the cells that stayed in
every window since the base (the rectangle of its window history) instead of walking its logs of
rises, and whole windows go out often. It must still send, cell for cell, what the robot
process's model (agent.vibit_sync.mark_sync, a scan of the whole window) sends."""

from pherocom.agent.vibit_rule import VibitRule
from pherocom.world.mass import MassConfig

from test_vibit_sync import _kernel_and_robot_models_agree


def test_a_crowd_sends_what_the_robot_models_send(monkeypatch):
    cfg = MassConfig.of(env="E1", robots=10, strategies="552", radius=5, steps=400, record_trails=True,
                        vibit=VibitRule("sync"))
    _kernel_and_robot_models_agree(cfg, 3, monkeypatch)
