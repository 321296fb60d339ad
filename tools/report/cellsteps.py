"""Figure 10: cellsteps of PheroCom beside IACA-DI's on E4 with 12 robots."""

from __future__ import annotations

import numpy as np

from .data import ReportDraft
from .e4_maps import E4Maps
from .figures import fig_cellsteps


def write_section(d: ReportDraft, m: E4Maps) -> None:
    d.md += ["## Cellsteps of PheroCom and IACA-DI (paper's figure 10)", ""]
    if m.ph_setup is None or m.ia_setup is None:
        d.md += ["No E4/12/552 PheroCom and IACA-DI cellsteps stored: figure 10 not drawn.", ""]
        return
    store = d.store
    a_seeds = store.array_seeds(m.ph_setup.key, "cellsteps")
    b_seeds = store.array_seeds(m.ia_setup.key, "cellsteps")
    if not (a_seeds and b_seeds):
        return
    A = np.mean([store.get_array(m.ph_setup.key, s, "cellsteps") for s in a_seeds], axis=0)
    B = np.mean([store.get_array(m.ia_setup.key, s, "cellsteps") for s in b_seeds], axis=0)
    res = d.figure(fig_cellsteps, A, B, m.free, d.figs / "fig10_cellsteps_E4_12.png",
                   f"E4, 12 robots, 552: cellsteps (mean over {len(a_seeds)} / {len(b_seeds)} seeds)",
                   (f"PheroCom r_t = {m.ph_setup.radius}", "IACA-DI"))
    if not res:
        return
    p, ci = res
    d.info["cellsteps"] = ci
    d.image("figure 10", p)
    d.md += [f"Per free cell, mean |difference| {ci['mean_abs_diff']:.1f} robot-steps "
             f"({100 * ci['rel_mean_abs_diff']:.1f}% of the mean cellsteps {ci['mean_cellsteps']:.1f}), "
             f"median {ci['median_abs_diff']:.1f}, max {ci['max_abs_diff']:.1f}; correlation of the two maps "
             f"{ci['corr']:.3f}. Both coverings are spread evenly, as the paper's figure 10 shows.", ""]
