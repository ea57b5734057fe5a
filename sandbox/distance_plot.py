"""How near the episodes came: the empirical distribution of each episode's goal distance
(``goal_distance`` in ``results.json``), at its closest and at its end, for several
``sandbox eval`` runs on one figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sandbox.atomic import figure_png


def read_distances(folder: str | Path, task: str | None = None
                   ) -> tuple[np.ndarray, np.ndarray, int]:
    """(closest, final) goal distances in metres of a run's episodes (of ``task`` only, when
    given) and how many of them succeeded. A folder without results, a task the run did
    not have, or episodes that recorded no goal distance (runs from before 2026-12-24, or a
    task without one) are refused with what is there."""
    path = Path(folder) / "results.json"
    if not path.is_file():
        raise FileNotFoundError(f"{folder}: no results.json (the --out of a `sandbox eval` run)")
    episodes = json.loads(path.read_text())["per_episode"]
    tasks = sorted({e["task"] for e in episodes})
    if task is not None:
        if task not in tasks:
            raise ValueError(f"{folder}: no episodes of {task!r}; its tasks: {', '.join(tasks)}")
        episodes = [e for e in episodes if e["task"] == task]
    elif len(tasks) > 1:
        raise ValueError(f"{folder}: episodes of {len(tasks)} tasks ({', '.join(tasks)}); "
                         "name one (--task)")
    kept = [e for e in episodes if e.get("closest_goal_distance") is not None]
    if not kept:
        raise ValueError(f"{folder}: its episodes recorded no goal distance (run before "
                         "goal distances were recorded, or a task without one)")
    closest = np.array([e["closest_goal_distance"] for e in kept], dtype=float)
    final = np.array([e["goal_distance"] for e in kept], dtype=float)
    return closest, final, sum(bool(e["success"]) for e in kept)


def plot_goal_distances(runs: dict[str, str | Path], out: str | Path, task: str | None = None,
                        threshold: float | None = None, title: str = "") -> Path:
    """``runs`` maps a label to an eval folder. Two panels, the share of episodes whose goal
    distance came under x at their closest and at their end, one curve per run (x in cm,
    up to 40); ``threshold`` (m) draws the task's success threshold."""
    if not runs:
        raise ValueError("plot_goal_distances needs at least one run")
    data = {label: read_distances(folder, task) for label, folder in runs.items()}
    with figure_png(out, nrows=1, ncols=2, figsize=(10.0, 3.8), dpi=120,
                    sharey=True) as (fig, axes):
        for ax, which, name in ((axes[0], 0, "at the episode's closest"),
                                (axes[1], 1, "at the episode's end")):
            for label, d in data.items():
                values = np.concatenate([[0.0], np.sort(100.0 * d[which])])
                share = np.arange(len(values)) / (len(values) - 1)
                ax.step(values, share, where="post",
                        label=f"{label} ({d[2]}/{len(d[which])} succeeded)")
            if threshold is not None:
                ax.axvline(100.0 * threshold, color="black", linestyle="--", linewidth=1,
                           label=f"success threshold {100 * threshold:g} cm")
            ax.set_xlim(0, 40)
            ax.set_ylim(0, 1.02)
            ax.set_xlabel(f"goal distance {name} (cm)")
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("share of episodes at or under")
        axes[1].legend(loc="lower right", fontsize=7)
        if title:
            fig.suptitle(title)
    return Path(out)
