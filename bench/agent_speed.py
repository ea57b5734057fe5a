"""SlotDiT agent throughput on this machine: control steps per second, episodes per hour, and
where the time goes (slot encoding, SlotDiT sampling, IDM, mink IK, physics, observation
rendering), in one process and with ``--workers`` processes.

    python bench/agent_speed.py [--agent slotdit] [--episodes 4] [--workers 2]
        [--sampling-steps 50] [--out bench/results/agent_speed.json]

It uses the shipped checkpoints (or ``SANDBOX_CHECKPOINTS``) on Block-4 block-to-block.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from sandbox.atomic import write_text_atomic  # noqa: E402
from sandbox.episode import EpisodeSpec, run_episode  # noqa: E402
from sandbox.evaluate import EvalConfig, evaluate, task_episode_seed  # noqa: E402
from sandbox.registry import agent_observation_size, get_task, make_agent  # noqa: E402

TASK = "lt-block4-b2b"


class Stopwatch:
    """Wraps a bound method so that its calls' wall time adds up in ``seconds``."""

    def __init__(self, owner, name: str) -> None:
        self.seconds, self.calls = 0.0, 0
        inner = getattr(owner, name)

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start
                self.calls += 1

        setattr(owner, name, timed)


def one_process(agent_name: str, episodes: int, options: dict[str, str]) -> dict:
    spec = get_task(TASK)
    size = agent_observation_size(agent_name, TASK)
    env = spec.make_env(image_size=size)
    base = env.unwrapped
    ik = Stopwatch(base.controller.ik, "solve")
    step = Stopwatch(base, "step")
    observe = Stopwatch(base, "_observation")
    stages: dict[str, float] = {}
    steps = successes = 0
    start = time.perf_counter()
    for ep in range(episodes):
        run = EpisodeSpec(task=TASK, agent=agent_name, seed=task_episode_seed(0, TASK, ep),
                          max_steps=200, episode=ep)
        agent = make_agent(agent_name, spec, env, run.agent_seed, options)
        result = run_episode(run, env, agent)
        steps += result.steps
        successes += result.success
        for k, v in agent.timings().items():
            stages[k] = stages.get(k, 0.0) + v
    wall = time.perf_counter() - start
    env.close()
    # env.step = IK + physics + the observation (state and, for image agents, the render)
    physics = step.seconds - ik.seconds - observe.seconds
    split = {**stages, "ik": ik.seconds, "physics": physics, "observation": observe.seconds}
    other = wall - sum(split.values())
    split["other"] = other
    return {"episodes": episodes, "successes": successes, "steps": steps, "wall_s": wall,
            "steps_per_s": steps / wall, "episodes_per_hour": 3600 * episodes / wall,
            "seconds": split, "share": {k: v / wall for k, v in split.items()}}


def pool(agent_name: str, episodes: int, workers: int, options: dict[str, str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        res = evaluate(EvalConfig(tasks=(TASK,), out=Path(tmp), agent=agent_name,
                                  episodes=episodes, workers=workers, video=False,
                                  progress=False, agent_options=tuple(options.items())))
    agg = res["aggregated"]
    steps = agg["mean_steps"] * agg["episodes"]
    return {"workers": workers, "episodes": agg["episodes"], "successes": agg["successes"],
            "wall_s": agg["eval_s"], "steps_per_s": steps / agg["eval_s"],
            "episodes_per_hour": 3600 * agg["episodes"] / agg["eval_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", default="slotdit")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sampling-steps", type=int, default=None,
                    help="DDIM steps per plan (default: the checkpoint's, 50)")
    ap.add_argument("--threads", type=int, default=2,
                    help="torch threads of the one-process run (default: 2; the evaluator's "
                    "--agent-threads defaults to 1)")
    ap.add_argument("--out", type=Path, default=Path("bench/results/agent_speed.json"))
    args = ap.parse_args()
    options = {} if args.sampling_steps is None else {"sampling_steps": str(args.sampling_steps)}
    torch.set_num_threads(args.threads)
    single = one_process(args.agent, args.episodes, options)
    print(json.dumps(single, indent=2))
    many = pool(args.agent, 2 * args.episodes, args.workers, options) if args.workers > 1 \
        else None
    if many:
        print(json.dumps(many, indent=2))
    out = {"agent": args.agent, "task": TASK, "options": options, "one_process": single,
           "workers": many, "torch_threads_one_process": args.threads,
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "date": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
