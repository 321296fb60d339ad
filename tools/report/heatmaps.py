"""Figure 9: the final pheromone map of each of the 12 robots on E4."""

from __future__ import annotations

from .data import ReportDraft
from .e4_maps import E4Maps
from .figures import fig_heatmaps


def write_section(d: ReportDraft, m: E4Maps) -> None:
    d.md += ["## Final pheromone maps of the 12 robots on E4 (paper's figure 9)", ""]
    if m.heat is None:
        d.md += ["No stored heatmaps: figure 9 not drawn.", ""]
        return
    p = d.figure(fig_heatmaps, m.heat, m.free, d.figs / "fig09_heatmaps_E4_12.png",
                 f"E4, 12 robots, 552, r_t = {m.ph_setup.radius}: final pheromone map of each robot (log psi)")
    if d.image("figure 9", p):
        d.md += ["Each robot knows its own neighbourhood best (bright = recently visited) and holds older, "
                 "gossiped copies of the rest.", ""]
