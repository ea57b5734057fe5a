"""Dataset generation speed and size, and clip-loading speed, at 224x224.

    python bench/generate_speed.py [--lt-episodes 30] [--cliport-episodes 15]

Generation runs one worker with one llvmpipe thread (LP_NUM_THREADS=1), so episodes per hour
per core is kept episodes / wall hours. The loader is timed on the LanguageTable dataset with
8-frame clips, in this process and with a 2-worker DataLoader.
"""

from __future__ import annotations

import os

os.environ.setdefault("LP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import sandbox  # noqa: E402
from sandbox.atomic import write_text_atomic  # noqa: E402
from sandbox.dataset.generator import GenerateConfig, generate  # noqa: E402


def gen(task: str, episodes: int, out: Path) -> dict:
    t, c = time.perf_counter(), time.process_time()
    info = generate(GenerateConfig(task=task, out=out, episodes=episodes, progress=False))
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    return {"episodes": info["total_episodes"], "frames": info["total_frames"],
            "wall_s": wall, "cpu_s": cpu,
            "episodes_per_hour_per_core": info["total_episodes"] / (wall / 3600),
            "mb_per_episode": info["_report"]["dataset_mb"] / info["total_episodes"],
            "frames_per_episode": info["total_frames"] / info["total_episodes"],
            "failed_attempts": info["_report"]["failed"]}


def loader_speed(root: Path, workers: int, batches: int = 20) -> float:
    from sandbox.dataset.loader import ClipDataset, clip_loader

    ds = ClipDataset(root, clip_length=8, sampling="random", clips_per_epoch=batches * 8)
    dl = clip_loader(ds, batch_size=8, num_workers=workers)
    next(iter(dl))  # start the workers before timing
    t = time.perf_counter()
    n = sum(len(b["instruction"]) for b in dl)
    return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lt-episodes", type=int, default=30)
    ap.add_argument("--cliport-episodes", type=int, default=15)
    ap.add_argument("--out", default="bench/results/generate_speed.json")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        res = {"lt-block4-b2b": gen("lt-block4-b2b", args.lt_episodes, tmp / "lt"),
               "cliport-seen": gen("cliport-seen", args.cliport_episodes, tmp / "cp")}
        res["loader_clips_per_s"] = {"in_process": loader_speed(tmp / "lt", 0),
                                     "2_workers": loader_speed(tmp / "lt", 2)}
    report = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
              "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "gl_backend": sandbox.GL_BACKEND, "image_size": [224, 224], "results": res}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps(report, indent=2))
    for name in ("lt-block4-b2b", "cliport-seen"):
        r = res[name]
        print(f"{name}: {r['episodes_per_hour_per_core']:.0f} episodes/hour/core, "
              f"{r['mb_per_episode']:.2f} MB/episode, {r['frames_per_episode']:.0f} frames/episode")
    lc = res["loader_clips_per_s"]
    print(f"loader: {lc['in_process']:.0f} clips/s in process, {lc['2_workers']:.0f} with 2 workers "
          f"(8 frames of 224x224)")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
