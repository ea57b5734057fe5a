"""Training throughput of SlotDiT and the IDM on each device: steps a second and training
windows (or transitions) a second, through the real trainers (``train_slotdit``,
``train_idm``) on synthetic latents of the image slot model's layout (7 slots of 64 values;
``--slot-dim`` / ``--num-slots`` for others).

Timing does not depend on the values, so the latents are random and the instructions' text
features are random too where the MiniLM package is not installed (a GPU node; the table
says which). Steps 1-10 are left out (warm-up: allocations, CUDA kernels); the rate is taken
from ``train.csv``'s wall clock over the steps after, and the validation at the end is not
counted. On a CUDA device the peak GPU memory is given, and with ``--check-against-cpu N``
the first N steps' losses are compared with the same run's on the CPU (the same batches,
levels and noise: they differ only as the devices' arithmetic does). The script needs none of
the simulator's packages, so it runs on a GPU node with torch alone (``PYTHONPATH=.``). Usage::

    python bench/train_speed.py --device cpu --batch 32 --batch 128 --steps 60
    PYTHONPATH=. python bench/train_speed.py --device cuda --dit-preset cpu --dit-preset paper \\
        --batch 32 --batch 256 --steps 300 --check-against-cpu 20 --out train_speed_gpu.json
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import tempfile
from datetime import date
from pathlib import Path

import numpy as np
import torch

from agents.device import describe, resolve
from agents.idm.train import train_idm
from agents.latents import Latents
from agents.slotdit.model import preset as dit_preset
from agents.slotdit.train import TrainConfig, train_slotdit

WARMUP = 10
BLOCKS = ("red moon", "blue cube", "green star", "yellow pentagon")


def synthetic_latents(episodes: int, length: int, slots: int, dim: int, seed: int = 0
                      ) -> Latents:
    g = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    texts = [f"push the {BLOCKS[i % 4]} to the {BLOCKS[(i + 1 + j) % 4]}"
             for i in range(4) for j in range(3)]
    return Latents.from_episodes(
        [torch.randn(length, slots, dim, generator=g) for _ in range(episodes)],
        [torch.randn(length, 2, generator=g) * 0.01 for _ in range(episodes)],
        [torch.rand(length, 2, generator=g) for _ in range(episodes)],
        [texts[rng.integers(len(texts))] for _ in range(episodes)],
        {"representation": "slots", "num_slots": slots, "slot_dim": dim,
         "slot_checkpoint": "synthetic", "encoding": "recurrent"})


def text_features(lat: Latents, path: Path) -> tuple[Path, str]:
    """MiniLM's features of the instructions where it is installed, else random ones of its
    shape (timing is the same)."""
    from agents.slotdit.text import normalise, save_text_features, write_text_features

    try:
        from agents.slotdit.text import MiniLMText

        return save_text_features(MiniLMText(), lat.instructions, path), "MiniLM"
    except ImportError:
        unique = sorted({normalise(t) for t in lat.instructions})
        write_text_features(path, torch.randn(len(unique), 20, 384) / 384 ** 0.5,
                            torch.ones(len(unique), 20, dtype=torch.bool), unique,
                            {"kind": "minilm", "max_tokens": 20})
        return path, "random (MiniLM not installed)"


def rate(run: Path, batch: int) -> tuple[float, float]:
    """Steps and samples a second from train.csv, after the warm-up steps."""
    with open(run / "train.csv") as f:
        rows = [(int(r["step"]), float(r["wall_s"])) for r in csv.DictReader(f)]
    (s0, t0), (s1, t1) = next(r for r in rows if r[0] >= WARMUP), rows[-1]
    steps = (s1 - s0) / max(t1 - t0, 1e-9)
    return steps, steps * batch


def loss_gap(a: Path, b: Path, steps: int) -> float:
    """The largest relative difference between two runs' losses over their first steps."""
    def losses(run: Path) -> list[float]:
        with open(run / "train.csv") as f:
            return [float(r["loss"]) for r in csv.DictReader(f)][:steps]
    la, lb = losses(a), losses(b)
    return max(abs(x - y) / max(abs(y), 1e-12) for x, y in zip(la, lb))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", action="append", help="cpu, cuda, ... (repeatable; default auto)")
    ap.add_argument("--dit-preset", action="append", help="cpu, paper (default cpu)")
    ap.add_argument("--batch", type=int, action="append", help="windows a step (default 32)")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--num-slots", type=int, default=7)
    ap.add_argument("--slot-dim", type=int, default=64)
    ap.add_argument("--threads", type=int, help="torch threads on the CPU")
    ap.add_argument("--check-against-cpu", type=int, default=0, metavar="N",
                    help="on a GPU: compare the first N steps' losses with a CPU run")
    ap.add_argument("--out", default="bench/results/train_speed.json")
    args = ap.parse_args()
    if args.steps < 2 * WARMUP:
        raise SystemExit(f"--steps must be at least {2 * WARMUP} (the {WARMUP} warm-up steps "
                         f"are not timed)")
    if args.threads:
        torch.set_num_threads(args.threads)
    devices = [resolve(d) for d in (args.device or ["auto"])]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lat = synthetic_latents(args.episodes, 16, args.num_slots, args.slot_dim)
        lat_path = lat.save(tmp / "latents.safetensors")
        feats, text_kind = text_features(lat, tmp / "text.safetensors")

        def train_dit(run: Path, cfg, tcfg: TrainConfig, dev) -> None:
            train_slotdit(lat_path, run, cfg, tcfg=tcfg, val_every=10 ** 9, ckpt_every=10 ** 9,
                          log_every=1, progress=False, device=dev, text_features=feats)

        for dev in devices:
            for name in args.dit_preset or ["cpu"]:
                cfg = dit_preset(name)
                for batch in args.batch or [32]:
                    run = tmp / f"dit-{dev.type}-{name}-{batch}"
                    if dev.type == "cuda":
                        torch.cuda.reset_peak_memory_stats(dev)
                    tcfg = TrainConfig(steps=args.steps, batch_size=batch, val_episodes=2,
                                       val_sampling_steps=2)
                    train_dit(run, cfg, tcfg, dev)
                    steps, windows = rate(run, batch)
                    check = {}
                    if args.check_against_cpu and dev.type != "cpu":
                        ref = tmp / f"{run.name}-on-cpu"
                        n = args.check_against_cpu
                        train_dit(ref, cfg, tcfg.with_(steps=n), "cpu")
                        check = {"loss_gap_vs_cpu": float(f"{loss_gap(run, ref, n):.2g}"),
                                 "compared_steps": n}
                    rows.append({"model": f"SlotDiT {name} (hidden {cfg.hidden}, depth "
                                          f"{cfg.depth})", "device": str(dev), "batch": batch,
                                 "steps_per_s": round(steps, 2),
                                 "samples_per_s": round(windows, 1),
                                 **({"peak_gpu_mib": round(torch.cuda.max_memory_allocated(dev)
                                                           / 2 ** 20)}
                                    if dev.type == "cuda" else {}), **check})
                    print(rows[-1], flush=True)
            run = tmp / f"idm-{dev.type}"
            train_idm(lat_path, run, steps=args.steps, batch_size=64, val_every=10 ** 9,
                      progress=False, device=dev)
            steps, pairs = rate(run, 64)
            rows.append({"model": "IDM (4 blocks, width 256)", "device": str(dev), "batch": 64,
                         "steps_per_s": round(steps, 2), "samples_per_s": round(pairs, 1)})
            print(rows[-1], flush=True)
    result = {"date": str(date.today()), "torch": torch.__version__,
              "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores,"
                         f" {torch.get_num_threads()} torch threads",
              "devices": [describe(d) for d in devices], "text_features": text_kind,
              "latents": f"synthetic, {args.num_slots} slots x {args.slot_dim}",
              "steps": args.steps, "rows": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"-> {args.out}")


if __name__ == "__main__":
    main()
