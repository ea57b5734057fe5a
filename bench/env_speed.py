"""Environment speed: steps/s with a 320x180, a 224x224 or no image; reset, IK, render FPS.

    python bench/env_speed.py [--steps 300] [--out bench/results/env_speed.json]

Ratios are against the original PyBullet LanguageTable measured on a 2-core CPU machine
(languagetable.md section 9): a default step with its 320x180 image took 85-122 ms under load
and 52.6 ms (Block-4) / 57.4 ms (Block-8) idle.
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
from sandbox.render import DEFAULT_FRAMING
from tasks.language_table.env import make_env

ORIGINAL_STEP_MS = {"block4": {"idle": 52.6, "contended": (104.0, 122.0)},
                    "block8": {"idle": 57.4, "contended": (85.0, 114.0)}}


def _time(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def bench_blocks(blocks: str, steps: int) -> dict:
    rng = np.random.default_rng(0)
    res: dict = {}
    # the original's 320x180 frame, no image, and the agents' 224x224 observation both ways
    # (squash, the default: the full view rendered 224x398 and resized; crop: rendered 224x224)
    for label, image, framing in (("with_image", (180, 320), DEFAULT_FRAMING),
                                  ("no_image", None, DEFAULT_FRAMING),
                                  ("224_squash", (224, 224), "squash"),
                                  ("224_crop", (224, 224), "crop")):
        env = make_env(blocks, "b2b", image_size=image, framing=framing)
        resets = _time(lambda: env.reset(seed=int(rng.integers(1 << 30))), 10)
        env.reset(seed=0)
        step_times = _time(lambda: env.step(rng.uniform(-0.1, 0.1, 2)), steps)
        res[f"reset_ms_{label}"] = 1e3 * float(np.median(resets))
        res[f"step_ms_{label}"] = 1e3 * float(np.median(step_times))
        res[f"steps_per_s_{label}"] = 1.0 / float(np.mean(step_times))
        if label == "with_image":
            ctl = env.controller
            env.reset(seed=1)
            xy_err, z_err = [], []
            for _ in range(steps):  # tracking at full speed (uniform random 0.1 m steps)
                env.step(rng.uniform(-0.1, 0.1, 2))
                err = ctl.effector_xyz(env.data) - ctl.target_xyz()
                xy_err.append(np.linalg.norm(err[:2]))
                z_err.append(abs(err[2]))
            res["tracking_error_mm_mean"] = 1e3 * float(np.mean(xy_err))
            res["tracking_error_mm_max"] = 1e3 * float(np.max(xy_err))
            res["height_error_mm_max"] = 1e3 * float(np.max(z_err))
            ik = _time(lambda: ctl.ik.solve(ctl.target_xyz(), ctl._quat, ctl.control_dt), 200)
            res["ik_solve_ms"] = 1e3 * float(np.median(ik))
            for size in ((224, 224), (180, 320)):
                r = env.renderer(size)
                r.rgb(env.data, "language_table")
                frames = _time(lambda: r.rgb(env.data, "language_table"), 100)
                res[f"render_fps_{size[0]}x{size[1]}"] = 1.0 / float(np.mean(frames))
        env.close()
    orig = ORIGINAL_STEP_MS[blocks]
    res["speedup_vs_original_idle"] = orig["idle"] / res["step_ms_with_image"]
    res["speedup_vs_original_contended"] = [c / res["step_ms_with_image"] for c in orig["contended"]]
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--out", default="bench/results/env_speed.json")
    args = ap.parse_args()
    report = {
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "gl_backend": sandbox.GL_BACKEND,
        "results": {b: bench_blocks(b, args.steps) for b in ("block4", "block8")},
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(report, indent=2))
    for b, r in report["results"].items():
        print(f"{b}: step {r['step_ms_with_image']:.2f} ms with image "
              f"({r['steps_per_s_with_image']:.0f} steps/s), {r['step_ms_no_image']:.2f} ms without "
              f"({r['steps_per_s_no_image']:.0f} steps/s); reset {r['reset_ms_with_image']:.1f} ms; "
              f"224x224 obs {r['step_ms_224_squash']:.2f} ms squash, "
              f"{r['step_ms_224_crop']:.2f} ms crop; IK {r['ik_solve_ms']:.2f} ms; "
              f"render {r['render_fps_224x224']:.0f} fps 224x224, "
              f"{r['render_fps_180x320']:.0f} fps 320x180; x{r['speedup_vs_original_idle']:.1f} vs "
              f"original idle, x{r['speedup_vs_original_contended'][0]:.1f}-"
              f"{r['speedup_vs_original_contended'][1]:.1f} vs its contended 85-122 ms; "
              f"tracking {r['tracking_error_mm_mean']:.1f} mm mean / {r['tracking_error_mm_max']:.1f}"
              f" mm max, height within {r['height_error_mm_max']:.1f} mm")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
