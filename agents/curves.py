"""Learning curves of training runs: a metric from each run's ``val.csv`` (or ``train.csv``)
against wall-clock minutes (or steps), several runs on one matplotlib figure."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sandbox.atomic import atomic_path  # noqa: E402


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
    of different scales on one axis. A missing column names the columns there are."""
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
        xs = [r[x] / 60.0 if x == "wall_s" else r[x] for r in rows]
        ys = [r[columns[0]] / r[columns[1]] if len(columns) == 2 else r[metric] for r in rows]
        ax.plot(xs, ys, marker="o", markersize=3, label=label)
    if target is not None:
        ax.axhline(target, color="grey", linestyle="--", linewidth=1, label=f"goal {target}")
    ax.set_xlabel("wall-clock minutes" if x == "wall_s" else x)
    ax.set_ylabel(metric)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return out
