"""``burst``: paper-scale SlotDiT training for a wall budget on a rented GPU, from a compact
latents cache (``compact-latents``) and an IDM trained on it.

Several DiT sizes train together (``agents.slotdit.burst``); then each one's plans are scored
on training and validation episodes (``eval-plans``' scores: ``plan`` is the plan actions'
error over the mean action's) and its EMA weights are written in float16 shards of at most
16 MiB, with ``manifest.json``: configs, steps, scores, each shard's sha256. ``import-burst``
makes a SlotDiT checkpoint of one of them; the closed loop then runs on the CPU."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from agents import device as devices
from agents.checkpoint import CheckpointError, file_sha256
from agents.cli.common import OnDevice, prepare
from agents.cli.compact_latents import MANIFEST
from agents.control.plan_quality import quick_plan_scores
from agents.idm.train import load_idm
from agents.latents import Latents
from agents.slotdit.burst import (
    BurstConfig,
    check_return,
    dit_configs,
    predictor_of,
    train_together,
)
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.train import TrainConfig, text_encoder
from agents.weight_shards import SHARD_BYTES, write_shards
from sandbox.atomic import write_text_atomic
from sandbox.output_lock import OutputBusyError, output_lock

BURST_MANIFEST = "manifest.json"


@dataclass(kw_only=True)
class Args(OnDevice):
    """train SlotDiTs for a wall budget on a GPU from a compact latents cache; write their
    EMA weights in shards"""

    cache: str
    """a compact latents cache folder (compact-latents): train.safetensors, val.safetensors"""
    idm: str
    """an IDM checkpoint trained on the cache, to score the plans"""
    out: str
    """output folder: the shards and manifest.json"""
    sizes: tuple[str, ...] = BurstConfig.sizes
    """DiT sizes trained together, WIDTHxDEPTH"""
    budget_min: float = 8.0
    """training minutes, for all the sizes together"""
    batch_size: int = BurstConfig.batch_size
    """windows per step of each model"""
    lr: float = BurstConfig.lr
    """peak learning rate (a cosine on the budget's clock after a 3% warmup)"""
    preset: str = BurstConfig.preset
    """the DiT preset the sizes change (cpu: the shipped recipe)"""
    no_bf16: bool = False
    """train in float32 on the GPU too"""
    text_features: str | None = None
    """the text encoder's outputs (encode-text), where the encoder is not installed"""
    score_episodes: int = 64
    """plans are scored on the first N training and N validation episodes"""
    score_horizon: int = 9
    """planned frames a scored plan has (the agent's 9)"""
    seed: int = 0
    """seed of the networks, the batches and the scored plans' noise"""
    no_progress: bool = False
    """no progress bar"""


def _cache(folder: Path) -> tuple[Latents, Latents, dict]:
    manifest_path = folder / MANIFEST
    if not manifest_path.is_file():
        raise FileNotFoundError(f"{folder} is not a compact latents cache (no {MANIFEST}); "
                                f"make one with `python -m agents compact-latents`")
    manifest = json.loads(manifest_path.read_text())
    if "val" not in manifest["files"]:
        raise ValueError(f"the cache {folder} has no validation latents to score plans on")
    for name, entry in manifest["files"].items():
        if file_sha256(folder / entry["file"]) != entry["sha256"]:
            raise ValueError(f"{folder / entry['file']} is not the file its manifest lists "
                             f"(sha256 differs)")
    return (Latents.load(folder / manifest["files"]["train"]["file"]),
            Latents.load(folder / manifest["files"]["val"]["file"]), manifest)


def _scores(pred, idm, lat: Latents, args: Args) -> dict:
    return quick_plan_scores(pred, idm, lat, args.score_episodes, args.score_horizon, args.seed)


def run_burst(args: Args, dev: torch.device) -> dict:
    out, start = Path(args.out), time.monotonic()
    train, val, cache_manifest = _cache(Path(args.cache))
    idm = load_idm(args.idm)
    text = text_encoder(TrainConfig(), args.text_features)
    cfg = BurstConfig(sizes=tuple(args.sizes), preset=args.preset, budget_s=60 * args.budget_min,
                      batch_size=args.batch_size, lr=args.lr, bf16=not args.no_bf16,
                      seed=args.seed)
    check_return(dit_configs(cfg, train, text))      # before any GPU time is spent
    trained, norm = train_together(cfg, train, text, lambda w: DiffusionConfig(window=w),
                                      dev, progress=not args.no_progress)
    models = []
    for t in trained:
        dcfg = DiffusionConfig(window=t.ema.cfg.window)
        pred = predictor_of(t, dcfg, text, norm, train.spec)
        scores = {"train": _scores(pred, idm, train, args), "val": _scores(pred, idm, val, args)}
        shards = write_shards(out, f"slotdit-{t.name}", t.ema.state_dict(), SHARD_BYTES)
        models.append({"size": t.name, "config": asdict(t.ema.cfg), "diffusion": asdict(dcfg),
                       "text": text.config(), "latent_norm": norm.to_dict(),
                       "latents": train.spec, "steps": t.steps, "params": t.params,
                       "scores": scores, "shards": shards})
    manifest = {"kind": "slotdit-burst", "burst": asdict(cfg), "models": models,
                "cache": {k: cache_manifest[k] for k in ("k", "map_sha256", "files")},
                "idm": args.idm, **devices.describe(dev), "torch": torch.__version__,
                "wall_s": round(time.monotonic() - start, 1)}
    write_text_atomic(out / BURST_MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest


def run(args: Args) -> int:
    dev = prepare(args, "burst")
    try:
        with output_lock(args.out):
            manifest = run_burst(args, dev)
    except (CheckpointError, ValueError, FileNotFoundError, OutputBusyError) as exc:
        raise SystemExit(f"burst: {exc}") from exc
    for m in manifest["models"]:
        print(f"{m['size']}: {m['steps']} steps, {m['params'] / 1e6:.2f} M parameters; plan "
              f"error train {m['scores']['train']['plan']:.3f}, val "
              f"{m['scores']['val']['plan']:.3f}")
    print(f"shards and manifest in {args.out}; `python -m agents import-burst {args.out} "
          f"--size SIZE --out CHECKPOINT` makes a checkpoint")
    return 0
