"""What one mass run allocates, by kind: checked before a run and shown by ``pherocom bench``.

``cfg`` is a world.mass.MassConfig, not imported: world/mass.py re-exports this module's names.
"""

from __future__ import annotations

from . import faults
from .lockstep import state_bytes


def engine_bytes(cfg: MassConfig) -> dict[str, int]:
    """Bytes one run allocates, by kind: the engine's state ('grids' = robots x H x W x 8 with
    gossip, one grid with IACA; 'per_robot'; 'per_cell'), 'heatmaps' (its float32 result),
    'trails' (int16 (x, y) per robot-step when recorded) and 'total'. Linear in robots: no
    n x n table."""
    m = cfg.gridmap
    iaca = cfg.scenario.radius.iaca
    radius = cfg.scenario.radius.kernel(m.shape)
    n = cfg.n_robots
    out = state_bytes(n, m.shape, m.n_rooms, cfg.n_steps, iaca, radius)
    out.pop("total")
    if cfg.fault_tag:  # the Gilbert-Elliott links and the latency ring
        out["faults"] = (n * n if cfg.loss.startswith("ge:") else 0) + faults.ring_bytes(n, cfg.latency, radius, m.shape)
    out["heatmaps"] = (1 if iaca else n) * m.shape[0] * m.shape[1] * 4
    out["trails"] = cfg.n_steps * n * 4 if cfg.record_trails else 0
    out["total"] = sum(out.values())
    return out
