"""Report section: team size and evaporation rate tuned per environment (the paper's future work (ii)).

For each of the seven environments three ``pherocom tune`` studies (STUDIES) search robots in
ROBOTS and beta in BETA (log scale) for task-points and for task-points per kB disseminated, and
beta alone at the paper's team size for task-points; code 552 and r_t = 6 fixed. Each measures
its best setup and the paper's setup (the environment's team and beta) on held-out seeds.
(Task-points alone always want more robots: a team of about as many robots as rooms scores a
task-point nearly every step, so that study's team size sits at the bound.) Then a rule from the environment's features
(free cells, rooms, mean room size, corridor share) to the tuned values, ``value = a + b *
ln(feature)`` with ``value`` the team size or log10(beta), is fitted on six environments (the
feature chosen by leave-one-out error among them) and checked on the seventh, LEFT_OUT.

    pherocom study tune --out runs/tune-study            # quick: ~25-40 min on 2 shared cores
    pherocom study tune --full --out runs/tune-study     # more trials and seeds (hours)

Every study is in OUT/tune.sqlite (resumable; optuna-dashboard opens it), every study's files in
OUT/<env>-<objective>/, the section in OUT/STUDY.md with OUT/figures/tune_*.png and tune.csv.

>>> f = features("E1")
>>> f["free cells"], f["rooms"], round(f["mean room size"], 1), round(f["corridor share"], 3)
(443, 7, 61.3, 0.032)
>>> r = fit_rule([{"env": e, "value": v} for e, v in (("E1", 1.0), ("E2", 1.2), ("E3", 0.8), ("E4", 3.0))], "E4")
>>> r["left_out"], r["feature"] in FEATURES
('E4', True)
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pherocom.world.maps import ENVIRONMENTS, load_env

ROBOTS = (2, 24)


@dataclass(frozen=True)
class Study:
    """One study per environment: its label, objective, and whether the team size is searched."""

    label: str
    objective: str
    team: bool  # False: the paper's team, beta alone

    def name(self, env: str) -> str:
        return f"{env}-{self.objective}" + ("" if self.team else "-paper-team")

    def params(self, env: str) -> list[str]:
        robots = f"robots={ROBOTS[0]}:{ROBOTS[1]}" if self.team else f"robots={load_env(env).defaults.robots}"
        return [robots, f"beta={BETA[0]}:{BETA[1]}:log", *FIXED]

    @property
    def targets(self) -> tuple[str, ...]:
        """What a rule is fitted to: the team size only where it was searched and not just the bound."""
        return ("robots", "log10 beta") if self.team and self.objective != "task-points" else ("log10 beta",)


STUDIES = (Study("task-points", "task-points", True), Study("per kB", "task-points-per-kb", True),
           Study("task-points, paper's team", "task-points", False))
OBJECTIVES = tuple(s.label for s in STUDIES)
BETA = (1e-4, 5e-2)
FIXED = ("strategies=552", "radius=6")
LEFT_OUT = "E2x2"  # chosen before any study ran: a 40x60 map whose 20x30 version is in the fit
FEATURES = ("free cells", "rooms", "mean room size", "corridor share")


@dataclass(frozen=True)
class Budget:
    trials: int
    seeds: int
    holdout: int
    steps: dict  # env -> steps (missing: the environment's own)


MODES = {"full": Budget(60, 5, 20, {}),
         "quick": Budget(24, 3, 10, {"E4": 40_000}),
         "tiny": Budget(4, 1, 2, {e: 600 for e in ENVIRONMENTS})}


def features(env: str) -> dict:
    """The environment's features: free cells, rooms, mean room size, share of free cells in no room."""
    m = load_env(env)
    free = int(m.free.sum())
    in_rooms = int((m.rooms > 0).sum())
    return {"free cells": free, "rooms": m.n_rooms, "mean room size": in_rooms / max(1, m.n_rooms),
            "corridor share": (free - in_rooms) / free}


def _spec(env: str, st: Study, b: Budget):
    from pherocom.world.mass import seed_range

    from .tune import make_spec
    from .tune_space import parse_params

    return make_spec(env, None, parse_params(st.params(env)), st.objective, b.steps.get(env), seed_range(b.seeds, 1),
                     b.holdout)


def run_studies(b: Budget, out: Path, pool, log: Callable[[str], None], progress: bool | None = None) -> list[dict] | None:
    """Every (environment, objective) study; its row of the table. None when interrupted."""
    from . import tune
    from .tune_outputs import holdout, write_outputs

    storage = str(out / "tune.sqlite")
    rows = []
    for env in ENVIRONMENTS:
        for st in STUDIES:
            spec, name = _spec(env, st, b), st.name(env)
            study = tune.open_study(spec, name, storage, b.trials, sampler_seed=1)
            tune.recover_stale(study)
            log(f"pherocom study tune: {name}: {tune.finished(study)} of {b.trials} trials finished")
            res = tune.optimise(study, spec, pool, b.trials, progress=progress, label=f"tune {name}")
            if res.interrupted:
                return None
            doc, _ = write_outputs(study, spec, holdout(study, spec, pool), out / name, storage)
            rows.append(_row(env, st, spec, doc) | near_best(study, spec))
    return rows


def _row(env: str, st: Study, spec, doc: dict) -> dict:
    best, paper = doc["best"][0], doc["paper"]
    d = load_env(env).defaults
    return {"env": env, "objective": st.label, **features(env), "steps": spec.steps,
            "robots": best["params"]["robots"], "beta": best["params"]["beta"],
            "tuned": best["holdout"]["values"][0], "tuned_se": best["holdout"]["se"][0],
            "paper_robots": d.robots, "paper_beta": d.beta,
            "paper": paper["values"][0], "paper_se": paper["se"][0], "trials": doc["trials"],
            "at_bound": st.team and best["params"]["robots"] in ROBOTS}


def near_best(study, spec) -> dict:
    """The ranges of robots and beta over the trials within 2 SE (the best's) of the best value:
    how flat the optimum is on the tuning seeds."""
    from optuna.trial import TrialState

    best = study.best_trial
    floor = best.values[0] - 2 * (best.user_attrs.get("se") or [0.0])[0]
    near = [spec.space.decode(t.params) for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if t.values[0] >= floor]
    return {"near_trials": len(near), "near_robots": (min(p["robots"] for p in near), max(p["robots"] for p in near)),
            "near_beta": (min(p["beta"] for p in near), max(p["beta"] for p in near))}


# ---------------------------------------------------------------------------
# the rule
# ---------------------------------------------------------------------------
def _fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    b, a = np.polyfit(x, y, 1) if np.ptp(x) > 0 else (0.0, float(np.mean(y)))
    return float(a), float(b)


def _loo_error(x: np.ndarray, y: np.ndarray) -> float:
    """Root mean square error of leave-one-out predictions."""
    err = []
    for i in range(len(x)):
        keep = np.arange(len(x)) != i
        a, b = _fit(x[keep], y[keep])
        err.append(a + b * x[i] - y[i])
    return float(np.sqrt(np.mean(np.square(err))))


def fit_rule(rows: list[dict], left_out: str = LEFT_OUT) -> dict:
    """``value = a + b ln(feature)`` on every environment but ``left_out``; the feature with the
    smallest leave-one-out error among them; its prediction and error on ``left_out``."""
    fit = [r for r in rows if r["env"] != left_out]
    test = next(r for r in rows if r["env"] == left_out)
    y = np.array([r["value"] for r in fit], float)
    scores = {}
    for f in FEATURES:
        x = np.array([math.log(max(features(r["env"])[f], 1e-6)) for r in fit])
        scores[f] = _loo_error(x, y)
    best = min(scores, key=scores.get)
    x = np.array([math.log(max(features(r["env"])[best], 1e-6)) for r in fit])
    a, b = _fit(x, y)
    pred = a + b * math.log(max(features(left_out)[best], 1e-6))
    return {"feature": best, "a": a, "b": b, "loo_rmse": scores, "left_out": left_out, "predicted": pred,
            "actual": test["value"], "error": pred - test["value"], "spread": float(np.std(y))}


def rules(rows: list[dict]) -> dict[tuple[str, str], dict]:
    """Per (objective, target): the fitted rule; targets 'robots' and 'log10 beta'."""
    get = {"robots": lambda r: float(r["robots"]), "log10 beta": lambda r: math.log10(r["beta"])}
    out = {}
    for st in STUDIES:
        mine = [r for r in rows if r["objective"] == st.label]
        for target in st.targets:
            out[st.label, target] = fit_rule([{"env": r["env"], "value": get[target](r)} for r in mine])
    return out


# ---------------------------------------------------------------------------
# the section
# ---------------------------------------------------------------------------
CSV_COLUMNS = ("env", "objective", *FEATURES, "steps", "robots", "beta", "tuned", "tuned_se", "paper_robots",
               "paper_beta", "paper", "paper_se", "at_bound")


def write_csv(rows: list[dict], path: Path) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            w.writerow([f"{r[c]:.6g}" if isinstance(r[c], float) else r[c] for c in CSV_COLUMNS])
    return path


def figure(rows: list[dict], path: Path) -> Path:
    """Tuned team size and beta against free cells, per objective, beside the paper's choices."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401 - matplotlib.ticker below

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for objective, colour in zip(OBJECTIVES, ("tab:blue", "tab:orange", "tab:green")):
        mine = [r for r in rows if r["objective"] == objective]
        x = [r["free cells"] for r in mine]
        for ax, key in zip(axes, ("robots", "beta")):
            ax.scatter(x, [r[key] for r in mine], c=colour, label=f"tuned, {objective}")
            for r in mine:
                ax.annotate(r["env"], (r["free cells"], r[key]), fontsize=7, xytext=(3, 2), textcoords="offset points")
    for ax, key, name in zip(axes, ("paper_robots", "paper_beta"), ("team size", "evaporation rate beta")):
        mine = [r for r in rows if r["objective"] == OBJECTIVES[0]]
        ax.scatter([r["free cells"] for r in mine], [r[key] for r in mine], marker="x", c="k", label="paper")
        ax.set_xscale("log")
        ax.set_xlabel("free cells")
        ax.set_ylabel(name)
        ax.legend(fontsize=7)
    axes[1].set_yscale("log")
    for ax in axes:
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    axes[0].axhline(ROBOTS[1], c="0.6", lw=0.8, ls="--")
    fig.suptitle("Tuned per environment (code 552, r_t = 6; the dashed line is the search's bound)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _rule_lines(rs: dict) -> list[str]:
    out = ["| objective | target | rule (fitted on 6 environments) | LOO RMSE of the 4 features | "
           f"{LEFT_OUT}: predicted | tuned | error |", "|---|---|---|---|---:|---:|---:|"]
    for (objective, target), r in rs.items():
        loo = ", ".join(f"{f} {v:.2f}" for f, v in r["loo_rmse"].items())
        out.append(f"| {objective} | {target} | {r['a']:.2f} {r['b']:+.2f} ln({r['feature']}) | {loo} | "
                   f"{r['predicted']:.2f} | {r['actual']:.2f} | {r['error']:+.2f} |")
    return out


def section(rows: list[dict], rs: dict, b: Budget, fig: str | None) -> list[str]:
    md = ["## Parameters tuned per environment (the paper's future work (ii))", "",
          f"`pherocom study tune`: three Optuna studies per environment (TPE, {b.trials} trials of {b.seeds} seeds, "
          "pruning at a quarter of the steps for task-points): robots in "
          f"{ROBOTS[0]}..{ROBOTS[1]} and beta in [{BETA[0]:g}, {BETA[1]:g}] (log) for task-points and for "
          "task-points per kB disseminated (unsigned frames), and beta alone at the paper's team for task-points; "
          f"code 552 and r_t = 6 fixed. The best setup and the paper's were then measured on {b.holdout} held-out "
          "seeds (never the tuning seeds): values are held-out means ± SE. *Near best*: the ranges of robots and "
          "beta over the trials within 2 SE of the best on the tuning seeds (a wide range is a flat optimum).", "",
          "| env | free cells | rooms | mean room | corridor | steps | objective | tuned robots | tuned beta | "
          "near best (robots; beta) | held out | paper (robots, beta) | paper held out |",
          "|---|---:|---:|---:|---:|---:|---|---:|---:|---|---:|---|---:|"]
    for r in rows:
        bound = " (bound)" if r["at_bound"] else ""
        (r0, r1), (b0, b1) = r["near_robots"], r["near_beta"]
        md.append(f"| {r['env']} | {r['free cells']} | {r['rooms']} | {r['mean room size']:.0f} | "
                  f"{r['corridor share']:.3f} | {r['steps']:,} | {r['objective']} | {r['robots']}{bound} | "
                  f"{r['beta']:.2g} | {r0}-{r1}; {b0:.2g}-{b1:.2g} | {r['tuned']:.4g} ± {r['tuned_se']:.2g} | "
                  f"{r['paper_robots']}, {r['paper_beta']:g} | {r['paper']:.4g} ± {r['paper_se']:.2g} |")
    md += [""]
    if fig:
        md += [f"![tuned parameters]({fig})", ""]
    md += [f"A rule `value = a + b ln(feature)` per objective and target, its feature chosen by leave-one-out "
           f"error on the six environments other than {LEFT_OUT}, then checked on {LEFT_OUT}:", ""]
    md += _rule_lines(rs) + [""]
    md += [f"- {obj}, {target}: " + ("**fails** on " if abs(r["error"]) > r["spread"] + 1e-9 else "holds on ") + f"{LEFT_OUT} "
           f"(error {r['error']:+.2f} against a spread of {r['spread']:.2f} over the six fitted environments)"
           for (obj, target), r in rs.items()]
    bound = sorted({r["env"] for r in rows if r["at_bound"]})
    if bound:
        md += [f"- the tuned team is at the search's bound ({ROBOTS[1]}) in {', '.join(bound)}: there the objective "
               "still grew with the team, and no rule can say more than the bound"]
    return md + [""]


def run_command(args, log: Callable[[str], None]) -> int:
    """``pherocom study tune``: every study (resumable), then OUT/STUDY.md, tune.csv and the figure."""
    from .paths import make_out_dir
    from .tune_pool import open_pool

    b = MODES["full" if args.full else ("tiny" if args.tiny else "quick")]
    out = make_out_dir(Path(args.out))
    (out / "figures").mkdir(exist_ok=True)
    pool = open_pool(args.scheduler, args.workers)
    try:
        rows = run_studies(b, out, pool, log, progress=False if args.no_progress else None)
    except KeyboardInterrupt:
        rows = None
    finally:
        pool.close()
    if rows is None:
        log(f"pherocom study tune: interrupted; the finished trials are in {out / 'tune.sqlite'}, run again to resume")
        return 130
    write_csv(rows, out / "figures" / "tune.csv")
    fig = figure(rows, out / "figures" / "tune_parameters.png")
    md = section(rows, rules(rows), b, str(fig.relative_to(out)))
    (out / "STUDY.md").write_text("\n".join(md))
    log(f"pherocom study tune: wrote {out / 'STUDY.md'}")
    return 0


def report_lines(out_dir: Path) -> list[str]:
    """REPORT.md's copy of the section when ``pherocom study tune --out OUT/tune-study`` wrote it
    (its compute, about half an hour, is not part of reproduce), else where to get it."""
    study = Path(out_dir) / "tune-study" / "STUDY.md"
    if not study.exists():
        return ["## Parameters tuned per environment (the paper's future work (ii))", "",
                f"Not run here: `pherocom study tune --out {Path(out_dir) / 'tune-study'}` (about half an hour on two "
                "cores, resumable) writes it, and the next report includes it.", ""]
    text = study.read_text().replace("](figures/", "](tune-study/figures/")
    return text.splitlines() + [""]
