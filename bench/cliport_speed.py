"""CLIPort put-block-in-bowl speed: reset, one pick-and-place, a render, a whole oracle episode.

    python bench/cliport_speed.py [--episodes 20] [--out bench/results/cliport_speed.json]

Times are process CPU seconds (the reference's stable figure) with wall time alongside. The
original (cliport.md section 9, PyBullet + TinyRenderer on a 2-core CPU machine) took 7.68 s
of CPU per reset, 1.32 s per pick-and-place primitive and 13.1 s per whole oracle episode.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import sandbox
from sandbox.atomic import write_text_atomic
from tasks.cliport.env import make_env
from tasks.cliport.oracle import PutBlockInBowlOracle

ORIGINAL_CPU_S = {"reset": 7.68, "pick_and_place": 1.32, "episode": 13.1}


class Clock:
    def __enter__(self):
        self.cpu, self.wall = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.cpu = time.process_time() - self.cpu
        self.wall = time.perf_counter() - self.wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--out", default="bench/results/cliport_speed.json")
    args = ap.parse_args()
    env = make_env("seen", "test")
    oracle = PutBlockInBowlOracle(env)
    resets, picks, steps, episodes, renders, frames_per_episode = [], [], [], [], [], []
    successes = 0
    primitive = env.controller.step

    def timed_primitive(*a, **k):  # the pick-and-place alone, inside env.step
        with Clock() as c:
            primitive(*a, **k)
        picks.append(c.cpu)

    env.controller.step = timed_primitive
    for ep in range(args.episodes):
        with Clock() as whole:
            with Clock() as c:
                obs, info = env.reset(seed=10001 + 2 * ep)
            resets.append(c.cpu)
            oracle.reset(obs, info)
            term = trunc = False
            while not (term or trunc):
                action = oracle.act(obs)
                with Clock() as c:
                    obs, _, term, trunc, info = env.step(action)
                steps.append(c.cpu)
        episodes.append(whole.cpu)
        successes += bool(info["success"])
    renderer = env.renderer((336, 336))
    for _ in range(50):
        with Clock() as c:
            renderer.rgb(env.data, "front")
        renders.append(c.cpu)
    # Frames a recorded episode produces (the video scale).
    rec = make_env("seen", "test", render_mode="rgb_array")
    rec.record_frames = True
    for ep in range(5):
        obs, info = rec.reset(seed=10001 + 2 * ep)
        o = PutBlockInBowlOracle(rec)
        n = len(rec.take_frames())
        term = trunc = False
        while not (term or trunc):
            obs, _, term, trunc, info = rec.step(o.act(obs))
            n += len(rec.take_frames())
        frames_per_episode.append(n)
    res = {
        "reset_cpu_s": float(np.mean(resets)),
        "pick_and_place_cpu_s": float(np.mean(picks)),
        "env_step_cpu_s": float(np.mean(steps)),
        "render_336_cpu_ms": 1e3 * float(np.median(renders)),
        "episode_cpu_s": float(np.mean(episodes)),
        "episodes": args.episodes, "oracle_successes": int(successes),
        "frames_per_recorded_episode": float(np.mean(frames_per_episode)),
    }
    res["speedup"] = {k: ORIGINAL_CPU_S[k] / res[f"{k}_cpu_s"] for k in ORIGINAL_CPU_S}
    report = {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "gl_backend": sandbox.GL_BACKEND, "results": res,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(report, indent=2))
    s = res["speedup"]
    print(f"reset {res['reset_cpu_s'] * 1e3:.1f} ms CPU (x{s['reset']:.0f}), pick-and-place "
          f"{res['pick_and_place_cpu_s'] * 1e3:.1f} ms (x{s['pick_and_place']:.0f}), render 336x336 "
          f"{res['render_336_cpu_ms']:.1f} ms, episode {res['episode_cpu_s'] * 1e3:.0f} ms "
          f"(x{s['episode']:.0f}); oracle {successes}/{args.episodes}; "
          f"{res['frames_per_recorded_episode']:.0f} frames per recorded episode")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
