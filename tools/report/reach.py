"""The radius at which PheroCom reaches IACA-DI: ours, the paper's data and the paper's reading."""

from __future__ import annotations

from ..paper import PAPER_READING
from .data import ReportDraft
from .draft import fmt_reach


def write_section(d: ReportDraft) -> None:
    d.md += ["## Radius at which PheroCom reaches IACA-DI", "",
             "Rule: the smallest finite r_t whose mean task-points ≥ IACA-DI mean − SE(IACA-DI mean). "
             "The paper reads one radius per environment off its charts.", "",
             "| configuration | strategy | ours | paper data, 100-run SE | paper data, SE at our n | paper's reading |",
             "|---|---|---:|---:|---:|---:|"]
    for gd in d.gds:
        d.md.append(f"| {gd.group.env}, {gd.group.robots} robots | {gd.group.code} | {fmt_reach(gd.our_reach())} "
                    f"| {fmt_reach(gd.ref_reach()) if gd.ref else '–'} | {fmt_reach(gd.ref_reach(gd.n_seeds)) if gd.ref else '–'} "
                    f"| {fmt_reach(PAPER_READING.get(gd.group.config))} |")
    d.md += ["", "Our quick runs have fewer seeds than the paper's 100, so our SE is wider and the rule accepts "
             "smaller radii; compare *ours* with the *SE at our n* column. Only the radii that were run can be found "
             "(quick mode skips some radii on E4).", ""]
