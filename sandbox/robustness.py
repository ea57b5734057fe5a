"""The robustness report of an evaluation over perturbed tasks: success per factor and level
beside the unperturbed baseline, as a table (``robustness.md``, with 95% Wilson intervals) and
a plot of success against level, one line per factor (``robustness.png``); and the task list
of such a grid (``ood_tasks``), which the ``ood`` suites are made of.

A row is one perturbed task of a single factor (``BASE@factor=level``); level 0 of every
factor is the unperturbed ``BASE`` itself (its episodes are the same scenes: perturbed tasks
are seeded as their base).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from sandbox.atomic import figure_png
from sandbox.perturb import FACTORS, LEVELS, levels_text
from sandbox.registry import PERTURB_SEPARATOR, get_task


def ood_tasks(base: str, factors: Iterable[str] | None = None,
              levels: Iterable[int] = LEVELS[1:]) -> tuple[str, ...]:
    """``base`` and ``base@factor=level`` for every factor (all of ``FACTORS`` unless given)
    at every level above 0."""
    names = list(FACTORS) if factors is None else list(factors)
    return (base, *(f"{base}{PERTURB_SEPARATOR}{levels_text({f: lv})}" for f in names
                    for lv in levels if lv))


class MergeError(ValueError):
    """Runs that cannot be reported together (other agents, episodes or seeds, a task in two
    runs with other results, or a run that is not finished)."""


MERGE_KEYS = ("agent", "agent_options", "agent_checkpoints", "episodes_per_task", "base_seed",
              "max_steps", "image_size", "framing")
"""What runs merged into one report must share."""


def _setting(meta: dict[str, Any], key: str) -> Any:
    """A run's setting as runs are compared: the checkpoints as the set used (per task in
    ``results.json``, the same for every task of one agent)."""
    value = meta.get(key)
    if key == "agent_checkpoints" and isinstance(value, dict):
        return sorted({json.dumps(v, sort_keys=True) for v in value.values()})
    return value


def _short(value: Any, limit: int = 160) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def merge_results(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The ``results.json`` of several runs of one agent (by their folder's name) as one, for a
    report over every factor they ran between them (e.g. factors added later, or cells run on
    several machines)."""
    if not runs:
        raise MergeError("no runs to merge")
    (first_name, first), *rest = runs.items()
    merged = {"metadata": {**{k: first["metadata"].get(k) for k in MERGE_KEYS},
                           "merged_runs": list(runs)}, "per_task": {}, "per_episode": []}
    where: dict[str, str] = {}
    for name, results in runs.items():
        meta = results["metadata"]
        if meta.get("partial"):
            raise MergeError(f"{name} is a partial run; finish it with --resume first")
        differ = [f"{k} {_short(_setting(meta, k))} (not {_short(_setting(first['metadata'], k))}"
                  f" as in {first_name})" for k in MERGE_KEYS
                  if _setting(meta, k) != _setting(first["metadata"], k)]
        if differ:
            raise MergeError(f"{name} was run with other settings: {'; '.join(differ)}")
        for task, agg in results["per_task"].items():
            episodes = [e for e in results["per_episode"] if e["task"] == task]
            if task in merged["per_task"]:
                if _outcomes(episodes) != _outcomes([e for e in merged["per_episode"]
                                                      if e["task"] == task]):
                    raise MergeError(f"task {task} is in {where[task]} and {name} with other "
                                     f"results; merge runs of distinct cells (or the same run)")
                continue
            merged["per_episode"] += episodes
            merged["per_task"][task], where[task] = agg, name
    return merged


def _outcomes(episodes: list[dict[str, Any]]) -> list[tuple[Any, ...]]:
    """What two runs of a task must share to be merged (timings may differ)."""
    return sorted((e.get("episode"), e.get("seed"), e.get("success"), e.get("steps"))
                  for e in episodes)


def robustness(results: dict[str, Any]) -> dict[str, Any] | None:
    """{base: {"baseline": aggregate, "factors": {factor: {level: aggregate}}}} for the
    single-factor perturbed tasks of ``results`` (None when it has none)."""
    out: dict[str, Any] = {}
    for task, agg in results["per_task"].items():
        if agg.get("not_run") or not agg["episodes"]:
            continue
        spec = get_task(task)
        if len(spec.perturb) != 1:
            continue
        (factor, level), = spec.perturb.items()
        entry = out.setdefault(spec.base, {"baseline": results["per_task"].get(spec.base),
                                           "factors": {}})
        entry["factors"].setdefault(factor, {})[int(level)] = agg
    order = list(FACTORS)
    for entry in out.values():      # rows in the factors' order, whatever the runs' order
        entry["factors"] = dict(sorted(entry["factors"].items(),
                                       key=lambda item: order.index(item[0])))
    return out or None


def _cell(agg: dict[str, Any] | None) -> str:
    if not agg or not agg.get("episodes"):
        return "-"
    low, high = agg["wilson_95"]
    return (f"{100 * agg['success_rate']:.0f}% ({agg['successes']}/{agg['episodes']}; "
            f"{100 * low:.0f}-{100 * high:.0f})")


def robustness_markdown(results: dict[str, Any]) -> str:
    """The table: a row per factor, its kind, level 0 (the baseline) to 3."""
    report = robustness(results) or {}
    meta = results["metadata"]
    lines = [f"# Robustness: agent `{meta['agent']}`", "",
             f"Success per perturbation factor and level (95% Wilson interval), "
             f"{meta['episodes_per_task']} episodes a cell, base seed {meta['base_seed']}; "
             f"level 0 is the unperturbed task, the same episodes' scenes at every level.", ""]
    for base, entry in report.items():
        lines += [f"## {base}", "", "| factor | kind | level 0 | level 1 | level 2 | level 3 |",
                  "|---|---|---|---|---|---|"]
        for factor, by_level in entry["factors"].items():
            cells = [_cell(entry["baseline"])] + [_cell(by_level.get(lv)) for lv in LEVELS[1:]]
            lines.append(f"| `{factor}` | {FACTORS[factor].doc.kind} | {' | '.join(cells)} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def write_robustness_plot(path: Path, results: dict[str, Any]) -> Path | None:
    """Success against level, a line per factor (vision solid, physics and control dashed),
    the baseline at level 0; one panel per base task. None where there is nothing to plot."""
    report = robustness(results)
    if not report:
        return None
    import matplotlib  # loaded by figure_png anyway: here for its colour map

    colors = matplotlib.colormaps["tab20"]
    with figure_png(path, nrows=1, ncols=len(report), figsize=(6.5 * len(report), 4.5),
                    dpi=120, squeeze=False) as (fig, axes):
        for ax, (base, entry) in zip(axes[0], report.items()):
            base_rate = (entry["baseline"] or {}).get("success_rate", np.nan)
            for i, (factor, by_level) in enumerate(entry["factors"].items()):
                levels = [0, *sorted(by_level)]
                rates = [base_rate, *(by_level[lv]["success_rate"] for lv in levels[1:])]
                style = "-" if FACTORS[factor].doc.kind == "vision" else "--"
                ax.plot(levels, rates, style, marker="os^Dv<>"[i % 7], label=factor,
                        linewidth=1.2, color=colors(i % 20))
            ax.axhline(base_rate, color="black", linewidth=0.8, alpha=0.5)
            ax.set_xticks(LEVELS)
            ax.set_xlabel("perturbation level (0 = none)")
            ax.set_ylabel("success rate")
            ax.set_ylim(-0.02, 1.05)
            ax.set_title(f"{base}: agent {results['metadata']['agent']}", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, ncol=2, loc="lower left")
    return path
