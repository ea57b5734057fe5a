"""Evaluation throughput by backend on this machine: episodes per second with local worker
processes (``--workers 1`` and ``2``) and with Ray (``--ray local``, 1 and 2 actors), each
run's whole wall time (Ray's start included), when its first episode finished, and its
steady rate from there to the last, and the check that every backend gives the same per-episode results.

    python bench/eval_scaling.py [--agent oracle] [--episodes 40] [--rounds 2]
        [--out bench/results/eval_scaling.json]

Rounds interleave the backends, so a busy machine slows them alike; the spread over rounds
is reported with the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from sandbox.atomic import write_text_atomic
from sandbox.evaluate import EvalConfig, _iter_results, check_config, plan_episodes

BACKENDS = {"workers 1": {"workers": 1}, "workers 2": {"workers": 2},
            "ray local, 1 actor": {"ray": "local", "ray_actors": 1},
            "ray local, 2 actors": {"ray": "local", "ray_actors": 2}}


def run_once(args: argparse.Namespace, backend: dict, out: Path) -> dict:
    """One run's wall time (the backend's start included), its steady rate (episodes after the
    first finished one, per second until the last) and its per-episode entries."""
    config = EvalConfig(tasks=(args.task,), out=out, agent=args.agent, episodes=args.episodes,
                        video=False, progress=False, agent_options=tuple(args.option),
                        **backend)
    check_config(config)
    start = time.perf_counter()
    finished, entries = [], []
    # the evaluator's own loop over the backend, timed at each finished episode
    for result in _iter_results(config, plan_episodes(config)):
        finished.append(time.perf_counter() - start)
        entries.append(result["entry"])
    wall = finished[-1]
    steady = (len(finished) - 1) / (finished[-1] - finished[0]) if len(finished) > 1 else 0.0
    return {"wall_s": wall, "episodes_per_s": args.episodes / wall, "first_s": finished[0],
            "steady_episodes_per_s": steady,
            "per_episode": sorted(entries, key=lambda e: e["episode"])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agent", default="oracle")
    parser.add_argument("--task", default="lt-block4-b2b")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--option", action="append", default=[], type=lambda s: tuple(
        s.split("=", 1)), help="an agent option KEY=VALUE (repeatable)")
    parser.add_argument("--out", type=Path, default=Path("bench/results/eval_scaling.json"))
    args = parser.parse_args()
    runs: dict[str, list[dict]] = {name: [] for name in BACKENDS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, backend in BACKENDS.items():
                run = run_once(args, backend, Path(tmp) / f"{r}-{name.replace(' ', '_')}")
                runs[name].append(run)
                print(f"round {r + 1} {name:>20}: {run['wall_s']:6.1f} s, "
                      f"{run['episodes_per_s']:.2f} episodes/s, first after "
                      f"{run['first_s']:.1f} s, then {run['steady_episodes_per_s']:.2f} "
                      f"episodes/s", flush=True)
    reference = runs["workers 1"][0]["per_episode"]
    same = all(run["per_episode"] == reference for rs in runs.values() for run in rs)
    summary = {name: {"median_wall_s": statistics.median(r["wall_s"] for r in rs),
                      "median_episodes_per_s": statistics.median(r["episodes_per_s"]
                                                                 for r in rs),
                      "median_first_episode_s": statistics.median(r["first_s"] for r in rs),
                      "median_steady_episodes_per_s": statistics.median(
                          r["steady_episodes_per_s"] for r in rs),
                      "episodes_per_s_rounds": [round(r["episodes_per_s"], 3) for r in rs]}
               for name, rs in runs.items()}
    report = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}",
              "agent": args.agent, "task": args.task, "episodes": args.episodes,
              "options": dict(args.option), "rounds": args.rounds,
              "same_per_episode_results": same, "backends": summary}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(report, indent=2))
    for name, s in summary.items():
        print(f"{name:>20}: {s['median_episodes_per_s']:.2f} episodes/s over the run "
              f"(rounds {s['episodes_per_s_rounds']}), {s['median_wall_s']:.1f} s; first "
              f"episode after {s['median_first_episode_s']:.1f} s, then "
              f"{s['median_steady_episodes_per_s']:.2f} episodes/s")
    print(f"same per-episode results on every backend: {same}; {args.out}")


if __name__ == "__main__":
    main()
