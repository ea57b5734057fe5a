"""Learning curves: a metric from each training run's ``val.csv`` (or ``train.csv``)
against wall-clock minutes (or steps), several runs on one matplotlib figure; and closed-loop
success against the predictor's training steps, from ``sandbox eval`` folders or recorded
results."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from agents import checkpoint as ckpt  # noqa: E402
from sandbox.atomic import atomic_path  # noqa: E402
from sandbox.wilson import wilson_interval  # noqa: E402


def read_log(path: str | Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = []
    for r in rows:
        out.append({k: float(v) if v not in ("", None) else float("nan") for k, v in r.items()})
    return out


def plot_curves(runs: dict[str, str | Path], metric: str, out: str | Path,
                x: str = "wall_s", log: str = "val.csv", title: str = "",
                target: float | None = None) -> Path:
    """``runs`` maps a label to a run folder; ``x`` is ``wall_s`` (plotted in minutes) or
    ``step``; ``metric`` is a column or a ratio of two (``mse/mse_static``), which puts runs
    of different scales on one axis. A missing column names the columns there are. A
    fine-tuned run (``train-slotdit --init``) starts where its init's training ended."""
    columns = metric.split("/")
    if len(columns) > 2 or not all(columns):
        raise ValueError(f"metric must be a column or 'a/b', got {metric!r}")
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    for label, folder in runs.items():
        rows = read_log(Path(folder) / log)
        for c in columns:
            if rows and c not in rows[0]:
                raise ValueError(f"{folder}/{log} has no column {c!r}; it has "
                                 f"{', '.join(rows[0])}")
        offset = fine_tune_offset(Path(folder), x)
        xs = [offset + (r[x] / 60.0 if x == "wall_s" else r[x]) for r in rows]
        ys = [r[columns[0]] / r[columns[1]] if len(columns) == 2 else r[metric] for r in rows]
        ax.plot(xs, ys, marker="o", markersize=3, label=label)
    if target is not None:
        ax.axhline(target, color="grey", linestyle="--", linewidth=1, label=f"goal {target}")
    ax.set_xlabel("wall-clock minutes" if x == "wall_s" else x)
    ax.set_ylabel(metric)
    return _finish(fig, ax, title, out)


def fine_tune_offset(folder: Path, x: str) -> float:
    """Steps (or minutes) of training before this run, when it was fine-tuned from a checkpoint."""
    path = folder / ckpt.CONFIG
    if not path.is_file():
        return 0.0
    before = ckpt.lineage(json.loads(path.read_text())).get("fine_tuned_from")
    if before is None:
        return 0.0
    return float(before["training_wall_minutes"] if x == "wall_s" else before["trained_steps"])


def _finish(fig, ax, title: str, out: str | Path, legend_size: float | None = None,
            legend_outside: bool = False) -> Path:
    """Title, grid and legend (``legend_outside``: right of the axes, clear of the data), then
    the figure written to ``out`` (a temporary name renamed)."""
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if legend_outside:
        ax.legend(fontsize=legend_size, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        ax.legend(fontsize=legend_size)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, bbox_inches="tight" if legend_outside else None)
    plt.close(fig)
    return out


def eval_point(folder: str | Path, steps: int | None = None) -> tuple[int, int, int]:
    """(predictor training steps, successes, episodes) of one ``sandbox eval`` folder; the steps
    come from the run's record of its checkpoints unless given (for runs made before it)."""
    path = Path(folder) / "results.json"
    if not path.is_file():
        raise ValueError(f"{path} does not exist; give a `sandbox eval` output folder")
    results = json.loads(path.read_text())
    agg = results["aggregated"]
    if steps is None:
        used = [c for c in (results["metadata"].get("agent_checkpoints") or {}).values() if c]
        found = {c["predictor"]["trained_steps"] for c in used if "predictor" in c}
        if len(found) != 1:
            raise ValueError(f"{path} does not record one predictor's training steps "
                             f"(found {sorted(found)}); give them as {folder}@STEPS")
        steps = found.pop()
    return int(steps), int(agg["successes"]), int(agg["episodes"])


def parse_point(item: str) -> tuple[int, int, int]:
    """One point of ``plot-success``: a ``sandbox eval`` folder (``FOLDER`` or
    ``FOLDER@STEPS``), or a recorded result ``SUCCESSES/EPISODES@STEPS`` (as the README's
    tables give it, for an eval whose folder is not at hand)."""
    where, _, steps = item.partition("@")
    if steps and not steps.isdigit():
        raise ValueError(f"{item!r}: the steps after '@' must be a whole number, got {steps!r}")
    if "/" in where and not Path(where).exists():
        succ, _, eps = where.partition("/")
        if not (succ.isdigit() and eps.isdigit() and steps):
            raise ValueError(f"{item!r} is neither an eval folder nor SUCCESSES/EPISODES@STEPS")
        if int(eps) < 1 or int(succ) > int(eps):
            raise ValueError(f"{item!r}: need 0 <= successes <= episodes and episodes >= 1")
        return int(steps), int(succ), int(eps)
    return eval_point(where, int(steps) if steps else None)


def plot_success(curves: dict[str, list[tuple[int, int, int]]], out: str | Path,
                 targets: dict[str, float] | None = None, title: str = "") -> Path:
    """Success rate (with 95% Wilson intervals) against the predictor's training steps, one
    line per agent; ``targets`` draws each agent's goal as a dashed line in its colour."""
    fig, ax = plt.subplots(figsize=(10.0, 3.8), dpi=120)     # room for the legend beside it
    markers = ("o", "s", "^", "D")     # another marker each time the 10 default colours repeat
    for i, (label, points) in enumerate(curves.items()):
        points = sorted(points)
        xs = [p[0] for p in points]
        ys = [100.0 * p[1] / p[2] for p in points]
        lo, hi = zip(*(wilson_interval(p[1], p[2]) for p in points))
        err = [[y - 100 * a for y, a in zip(ys, lo)], [100 * b - y for y, b in zip(ys, hi)]]
        line = ax.errorbar(xs, ys, yerr=err, marker=markers[i // 10 % 4], markersize=4,
                           capsize=3,
                           label=f"{label} ({', '.join(str(p[2]) for p in points)} episodes)")
        if targets and label in targets:
            ax.axhline(targets[label], color=line[0].get_color(), linestyle="--", linewidth=1)
    ax.set_xlabel("predictor training steps")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    return _finish(fig, ax, title, out, legend_size=8, legend_outside=True)
