"""``pherocom reproduce``: the paper's evaluation, figures and REPORT.md.

:func:`make_plan` (plan.py) lists the mass-experiment setups of a mode (quick, full, or the
hidden tiny one for tests); ``tools.sweep.run_sweep`` runs whatever of it is not stored yet;
:func:`write_report` (write.py) reads the store and writes the figures and ``REPORT.md``, each
figure next to the paper's own numbers (``world/paper_mass_results.csv``, 100 runs per setup).
data.py holds the numbers the sections read, draft.py the markdown they append to,
estimates.py the plan line's time per section (rule_timing.py times the ViBIT rules for it), and each other module one section.
"""

from .data import GroupData, ReportDraft, collect, iaca_equivalent_comm, reach_radius
from .draft import Draft, SwarmRunner
from .estimates import reference_figure_seconds, runs_rule_sections, section_estimates
from .plan import CODES, R_ALL, TRAIL_CODES, Group, Plan, make_plan, seconds_by_team
from .rule_timing import rule_costs
from .write import write_report

__all__ = ["CODES", "R_ALL", "TRAIL_CODES", "Draft", "Group", "GroupData", "Plan", "ReportDraft", "SwarmRunner",
           "collect", "iaca_equivalent_comm", "make_plan", "reach_radius", "reference_figure_seconds",
           "rule_costs", "runs_rule_sections", "seconds_by_team", "section_estimates", "write_report"]
