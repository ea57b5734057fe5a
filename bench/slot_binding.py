"""Do the image slots keep the objects over a closed-loop episode? For every frame an agent sees,
the slot model encodes it two ways: recurrently (from the previous frame's slots through its
transition, one Slot Attention iteration, as ``encode-latents`` does by default) and afresh
(from the initial slots, the first frame's iterations). Each encoding's decoder masks are scored
against the ground-truth segmentation: an object is *owned* in a frame when one slot has IoU
>= 0.5 with it and is no other object's best slot (``agents.slots.metrics.ownership`` on one
frame), and an *owner change* is an object whose best slot differs from the previous frame's.

    python bench/slot_binding.py [--agent slotdit] [--episodes 8] [--option execute=3 ...]
        [--out bench/results/slot_binding.json]

The agent drives the episodes (default: ``slotdit`` with the shipped checkpoints, or
``SANDBOX_CHECKPOINTS``, 10 DDIM steps) on Block-4 block-to-block, seeds as ``sandbox eval
--seed 0``; the slot model is the agent's own. Both encodings see the same frames whichever one
the agent uses.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from agents.slots import metrics  # noqa: E402
from agents.slots.encode import ENCODINGS  # noqa: E402
from agents.slots.model import preprocess_labels  # noqa: E402
from sandbox.atomic import write_text_atomic  # noqa: E402
from sandbox.episode import EpisodeSpec  # noqa: E402
from sandbox.evaluate import task_episode_seed  # noqa: E402
from sandbox.registry import agent_observation_framing, agent_observation_size, get_task, make_agent  # noqa: E402

TASK = "lt-block4-b2b"
BINS = ((0, 10), (10, 50), (50, 100), (100, 10**9))   # step ranges the table reports


@torch.no_grad()
def frame_binding(model, slots: torch.Tensor, labels: np.ndarray) -> tuple[float, dict]:
    """Slots (S, D) of one frame and its labels (h, w) -> (fraction of objects owned,
    {object: its best slot})."""
    _, masks = model.decode(slots[None, None])
    pred = model.masks_at_image_size(masks)[0].argmax(1).numpy()        # (1, h, w)
    own = metrics.ownership(pred, labels[None], model.cfg.num_slots)
    ious = metrics.slot_ious(pred[0], labels, list(own), model.cfg.num_slots)
    best = {o: int(row.argmax()) for o, row in zip(own, ious)}
    return float(np.mean(list(own.values()))) if own else float("nan"), best


@torch.no_grad()
def run(agent_name: str, episodes: int, options: dict[str, str], max_steps: int) -> list[dict]:
    task = get_task(TASK)
    size = agent_observation_size(agent_name, TASK)       # the slot model's frame size
    env = task.make_env(image_size=size, render_size=size, max_episode_steps=max_steps,
                        framing=agent_observation_framing(agent_name, TASK))
    rows = []
    try:
        for ep in tqdm(range(episodes), desc="slot binding", unit="ep"):
            spec = EpisodeSpec(task=TASK, agent=agent_name, seed=task_episode_seed(0, TASK, ep),
                               max_steps=max_steps, episode=ep)
            agent = make_agent(agent_name, task, env, spec.agent_seed, options)
            observer = getattr(agent, "observer", None)
            image = getattr(observer, "image", observer)      # a readout agent's image observer
            model = getattr(image, "model", None)
            if model is None:
                raise SystemExit(f"agent {agent_name!r} observes no image slots")
            obs, info = env.reset(seed=spec.seed)
            agent.reset(obs, info)
            gens = {e: torch.Generator().manual_seed(spec.agent_seed) for e in ENCODINGS}
            prev, last = None, {e: None for e in ENCODINGS}
            owned = {e: [] for e in ENCODINGS}
            changes = {e: 0 for e in ENCODINGS}
            steps, done = 0, False
            while not done and steps < max_steps:
                labels = preprocess_labels(model.cfg, torch.from_numpy(
                    env.unwrapped.segmentation(size)[0][None]))[0].numpy()
                frame = image.frame(obs)
                prev, _ = model.encode_step(frame, prev, generator=gens["recurrent"])
                fresh, _ = model.encode_step(frame, None, generator=gens["fresh"])
                for e, slots in (("recurrent", prev[0]), ("fresh", fresh[0])):
                    frac, best = frame_binding(model, slots, labels)
                    owned[e].append(frac)
                    if last[e] is not None:
                        changes[e] += sum(best[o] != last[e].get(o, best[o]) for o in best)
                    last[e] = best
                obs, _, term, trunc, info = env.step(agent.act(obs))
                steps += 1
                done = term or trunc
            rows.append({"episode": ep, "seed": spec.seed, "success": bool(info["success"]),
                         "steps": steps, "owned": owned, "owner_changes": changes})
    finally:
        env.close()
    return rows


def summary(rows: list[dict]) -> dict:
    out = {}
    for e in ENCODINGS:
        per_bin = []
        for lo, hi in BINS:
            vals = [v for r in rows for t, v in enumerate(r["owned"][e]) if lo <= t < hi]
            per_bin.append(float(np.nanmean(vals)) if vals else None)
        steps = sum(r["steps"] for r in rows)
        out[e] = {"owned_by_steps": per_bin,
                  "owner_changes_per_step": sum(r["owner_changes"][e] for r in rows) / steps}
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agent", default="slotdit")
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--max-steps", type=int, default=200)
    p.add_argument("--option", action="append", default=["sampling_steps=10"],
                   metavar="KEY=VALUE", help="agent option (repeatable; sampling_steps=10 given)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default="bench/results/slot_binding.json")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    options = dict(o.split("=", 1) for o in args.option)
    rows = run(args.agent, args.episodes, options, args.max_steps)
    result = {"agent": args.agent, "task": TASK, "options": options, "episodes": args.episodes,
              "successes": sum(r["success"] for r in rows), "bins": [list(b) for b in BINS],
              "summary": summary(rows), "per_episode": rows,
              "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}",
              "date": datetime.now(timezone.utc).strftime("%Y-%m-%d")}
    write_text_atomic(Path(args.out), json.dumps(result, indent=1))
    print(f"{args.agent} {options}: {result['successes']}/{args.episodes} succeeded")
    labels = [f"{lo}+" if hi == BINS[-1][1] else f"{lo}-{hi - 1}" for lo, hi in BINS]
    print("objects owned, steps   " + "  ".join(f"{x:>5}" for x in labels)
          + "   owner changes/step")
    for e, s in result["summary"].items():
        cells = "  ".join("    -" if v is None else f"{v:5.2f}" for v in s["owned_by_steps"])
        print(f"{e:<22} {cells}   {s['owner_changes_per_step']:.2f}")
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
