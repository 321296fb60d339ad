"""Figure 7: communication per r_t as a share of IACA-DI's, and the E4/12/552 reading at r_t = 13."""

from __future__ import annotations

from pherocom.world.maps import load_env

from ..paper import PAPER_HEADLINE
from .data import ReportDraft, iaca_equivalent_comm
from .figures import fig_communication


def write_section(d: ReportDraft) -> None:
    d.md += ["## Communication cost per r_t against IACA-DI (paper's figure 7)", "",
             "Transmissions = accepted aggregations, data = cells received (the paper's convention), as a percentage "
             "of what IACA-DI's equivalent (unlimited-range whole-map gossip) needs. Our IACA-DI equivalent is "
             "measured from our r_t = ∞ runs where they exist; on E4 unlimited range costs about two minutes per run, "
             "so it is computed as 0.75·N(N−1)·T aggregations of H·W cells (exact in expectation for the lockstep "
             "engine; the table below checks the formula against the measured r_t = ∞ runs).", ""]
    for (env, robots), lst in d.configs.items():
        p = d.figure(fig_communication, lst, d.figs / f"fig07_communication_{env}_{robots}.png",
                     f"{env}, {robots} robots: communication relative to IACA-DI (ours blue, paper red)")
        d.image(f"figure 7, {env} {robots} robots", p)
    d.md += ["| configuration | IACA-DI equivalent transmissions ours | source | paper's IACA-DI transmissions "
             "| formula 0.75·N(N−1)·T |", "|---|---:|---|---:|---:|"]
    for gd in d.gds:
        a, c, src = gd.iaca_comm()
        s0 = gd.group.setup(gd.group.radii[0])
        fa, _ = iaca_equivalent_comm(s0.robots, s0.steps, load_env(s0.env).shape)
        pa = gd.ref.get("iaca")
        d.md.append(f"| {gd.group.name} | {a:,.0f} | {src} | {f'{pa.aggregations_mean:,.0f}' if pa else '–'} "
                    f"| {fa:,.0f} |")
    d.md += [""]
    e4 = next((gd for gd in d.gds if (gd.group.env, gd.group.robots, gd.group.code) == ("E4", 12, "552")), None)
    if e4 is None or "13" not in e4.ours:
        return
    a, c, _ = e4.iaca_comm()
    v = e4.ours["13"]
    tx, dc = 100 * v["aggregations_mean"] / a, 100 * v["cells_received_mean"] / c
    line = (f"E4, 12 robots, 552, r_t = 13: ours **{tx:.2f}%** of IACA-DI's transmissions and **{dc:.3f}%** of its "
            f"data; the paper's text says {PAPER_HEADLINE['E4_12_tx_pct_r13']}% and {PAPER_HEADLINE['E4_12_data_pct_r13']}%")
    if "13" in e4.ref and "iaca" in e4.ref:
        p13, pia = e4.ref["13"], e4.ref["iaca"]
        line += (f", while the paper's own CSV gives {100 * p13.aggregations_mean / pia.aggregations_mean:.2f}% and "
                 f"{100 * p13.cells_received_mean / pia.cells_received_mean:.3f}% (so the text's percentages use a "
                 "different base than the CSV's IACA-DI column)")
    d.md += [line + ".", ""]
    d.info["e4_tx_pct"], d.info["e4_data_pct"] = tx, dc
