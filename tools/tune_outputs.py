"""``pherocom tune``'s results: held-out measurements, the trials CSV, the Pareto front, the importances.

Files in ``--out``: ``best.json`` (the best parameters with their tuning and held-out values and
SEs, and the paper's setup on the same held-out seeds), ``trials.csv`` (every trial),
``importances.png`` (PED-ANOVA, Optuna's importance evaluator that needs no scikit-learn; one
panel per objective), and for ``pareto`` ``pareto.csv`` and ``pareto.png``.

>>> spread([10, 20, 30, 40, 50], 3)
[10, 30, 50]
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

from .tune import MAX_FRONT, POLL_SECONDS, TuneSpec, objective_values
from .tune_space import OBJECTIVE_LABELS


def spread(items: list, n: int) -> list:
    """At most ``n`` of ``items``, evenly spaced, both ends kept."""
    if len(items) <= n:
        return list(items)
    return [items[round(i * (len(items) - 1) / (n - 1))] for i in range(n)]


def chosen_trials(study, spec: TuneSpec) -> list:
    """The best trial, or the Pareto front (by task-points, at most MAX_FRONT of it)."""
    from optuna.trial import TrialState

    if not study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        return []
    if spec.objective != "pareto":
        return [study.best_trial]
    return spread(front(study), MAX_FRONT)


def front(study) -> list:
    """The Pareto front by task-points, one trial per parameter set (a sampler may propose one twice)."""
    seen, out = set(), []
    for t in sorted(study.best_trials, key=lambda t: (t.values[0], t.number)):
        key = tuple(sorted(t.params.items()))
        if key not in seen:
            seen.add(key)
            out.append(t)
    return out


def holdout(study, spec: TuneSpec, pool) -> dict:
    """Measure the chosen trials and the paper's setup on the held-out seeds (stored with the study)."""
    have = dict(study.user_attrs.get("holdout") or {})
    targets = {"paper": spec.paper_params()}
    targets |= {str(t.number): spec.space.decode(t.params) for t in chosen_trials(study, spec)}
    todo = {k: p for k, p in targets.items() if k not in have}
    futures = {(k, s): pool.submit(spec.config(p).to_json(), (s,)) for k, p in todo.items() for s in spec.holdout}
    try:
        while any(not f.done() for f in futures.values()):
            time.sleep(POLL_SECONDS)
    except KeyboardInterrupt:
        pool.cancel(list(futures.values()))
        raise
    measures = {k: [futures[k, s].result()["seeds"][0] for s in spec.holdout] for k in todo}
    paper_tp = None
    if "paper" in measures:
        paper_tp = sum(m["task_points"] for m in measures["paper"]) / len(spec.holdout)
    else:
        paper_tp = have["paper"]["task_points"]
    for k, ms in measures.items():
        values, ses = objective_values(spec.objective, ms, paper_tp)
        tp = [m["task_points"] for m in ms]
        have[k] = {"values": values, "se": ses, "task_points": sum(tp) / len(tp), "seeds": list(spec.holdout),
                   "params": {n: _json_value(v) for n, v in targets[k].items()}}
    study.set_user_attr("holdout", have)
    return have


def _json_value(v):
    return "inf" if v is None else v


def _fmt(v: float) -> str:
    return f"{v:.6g}" if isinstance(v, float) and math.isfinite(v) else str(v)


def write_trials_csv(study, spec: TuneSpec, path: Path) -> int:
    names = [p.name for p in spec.space.searched]
    labels = OBJECTIVE_LABELS[spec.objective]
    cols = ["number", "state", *names, *labels, *(f"{lab} se" for lab in labels), "quarter_task_points",
            "seeds", "wall_seconds"]
    rows = 0
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for t in study.get_trials(deepcopy=False):
            vals = list(t.values or [])
            vals += [""] * (len(labels) - len(vals))
            se = list(t.user_attrs.get("se") or [""] * len(labels))
            seeds = t.user_attrs.get("seeds") or []
            w.writerow([t.number, t.state.name, *(t.params.get(n, "") for n in names), *map(_fmt, vals), *map(_fmt, se),
                        _fmt(t.user_attrs.get("quarter", "")), len(seeds),
                        _fmt(round(sum(m["wall_seconds"] for m in seeds), 3))])
            rows += 1
    return rows


def write_pareto(study, spec: TuneSpec, held: dict, out: Path) -> list[Path]:
    """pareto.csv (the whole front with the held-out values of the measured points) and pareto.png."""
    from optuna.trial import TrialState

    points = front(study)
    names = [p.name for p in spec.space.searched]
    csv_path = out / "pareto.csv"
    with csv_path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["number", *names, "task_points", "task_points_se", "bytes_per_dissemination", "bytes_se",
                    "holdout_task_points", "holdout_task_points_se", "holdout_bytes", "holdout_bytes_se"])
        for t in points:
            h = held.get(str(t.number))
            hv = [*h["values"], *h["se"]] if h else ["", "", "", ""]
            se = t.user_attrs.get("se") or ["", ""]
            w.writerow([t.number, *(t.params.get(n, "") for n in names), *map(_fmt, (t.values[0], se[0], t.values[1], se[1])),
                        *map(_fmt, (hv[0], hv[2], hv[1], hv[3]))])
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.scatter([t.values[1] for t in done], [t.values[0] for t in done], s=12, c="0.7", label="trials (tuning seeds)")
    ax.plot([t.values[1] for t in points], [t.values[0] for t in points], "o-", c="tab:red", ms=4, label="Pareto front")
    pts = [(held[str(t.number)]) for t in points if str(t.number) in held]
    if pts:
        ax.errorbar([p["values"][1] for p in pts], [p["values"][0] for p in pts], xerr=[p["se"][1] for p in pts],
                    yerr=[p["se"][0] for p in pts], fmt="s", c="tab:blue", ms=4, capsize=2, label="held-out seeds")
    ax.set_xlabel("bytes per dissemination (unsigned frames)")
    ax.set_ylabel("task-points")
    ax.set_title(f"{_where(spec)}: task-points against bytes")
    ax.legend(fontsize=8)
    fig.tight_layout()
    png = out / "pareto.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return [csv_path, png]


def _where(spec: TuneSpec) -> str:
    return spec.base.get("env") or Path(spec.base.get("map_path") or "map").name


def importances(study, spec: TuneSpec) -> dict[str, dict[str, float]]:
    """Per objective: the searched parameters' PED-ANOVA importances ({} when there are too few trials)."""
    import warnings

    from optuna.importance import PedAnovaImportanceEvaluator, get_param_importances

    out = {}
    for i, label in enumerate(OBJECTIVE_LABELS[spec.objective]):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                imp = get_param_importances(study, evaluator=PedAnovaImportanceEvaluator(),
                                            target=lambda t, i=i: t.values[i])
        except (RuntimeError, ValueError, ZeroDivisionError):
            imp = {}
        out[label] = {k: float(v) for k, v in imp.items()}
    return out


def write_importances(imp: dict[str, dict[str, float]], spec: TuneSpec, path: Path) -> Path | None:
    if not any(imp.values()):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(imp), figsize=(4.2 * len(imp), 0.5 + 0.45 * len(spec.space.searched) + 1.2),
                             squeeze=False)
    for ax, (label, d) in zip(axes[0], imp.items()):
        names = sorted(d, key=d.get)
        ax.barh(names, [d[n] for n in names], color="tab:green")
        ax.set_xlabel("importance (PED-ANOVA)")
        ax.set_title(label, fontsize=9)
    fig.suptitle(f"{_where(spec)}: parameter importances", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def best_json(study, spec: TuneSpec, held: dict, imp: dict, storage: str) -> dict:
    from optuna.trial import TrialState

    counts = {s.name.lower(): len(study.get_trials(deepcopy=False, states=(s,)))
              for s in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)}
    best = []
    for t in chosen_trials(study, spec):
        h = held.get(str(t.number), {})
        best.append({"trial": t.number, "params": {k: _json_value(v) for k, v in spec.space.decode(t.params).items()},
                     "tuning": {"values": list(t.values), "se": t.user_attrs.get("se"), "seeds": list(spec.seeds)},
                     "holdout": {"values": h.get("values"), "se": h.get("se"), "task_points": h.get("task_points"),
                                 "seeds": h.get("seeds")}})
    return {"study": study.study_name, "storage": storage, "objective": spec.objective,
            "objectives": list(OBJECTIVE_LABELS[spec.objective]), "where": _where(spec), "steps": spec.steps,
            "space": spec.space.describe(), "trials": counts, "best": best, "paper": held.get("paper"),
            "importances": imp}


def write_outputs(study, spec: TuneSpec, held: dict, out: Path, storage: str) -> tuple[dict, list[Path]]:
    """Every output file; returns best.json's content and the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "trials.csv"]
    write_trials_csv(study, spec, paths[0])
    if spec.objective == "pareto" and chosen_trials(study, spec):
        paths += write_pareto(study, spec, held, out)
    imp = importances(study, spec)
    p = write_importances(imp, spec, out / "importances.png")
    paths += [p] if p else []
    doc = best_json(study, spec, held, imp, storage)
    (out / "best.json").write_text(json.dumps(doc, indent=1))
    return doc, [out / "best.json", *paths]
