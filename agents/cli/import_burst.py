"""``import-burst``: a SlotDiT checkpoint from the shards a ``burst`` wrote (each checked
against its sha256), with the burst's configs, steps and plan scores in its config."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from agents.checkpoint import CheckpointError
from agents.cli.burst import BURST_MANIFEST
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.latent_norm import LatentNorm
from agents.slotdit.model import DiTConfig, SlotDiT
from agents.slotdit.predictor import save_predictor
from agents.slotdit.text import make_text_encoder
from agents.weight_shards import ShardError, read_shards


@dataclass(kw_only=True)
class Args:
    """a SlotDiT checkpoint from a burst's shards"""

    burst: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="DIR")]
    """the folder a burst wrote (its shards and manifest.json)"""
    size: str | None = None
    """which of its models (WIDTHxDEPTH; default: the one with the lowest validation plan
    error)"""
    out: str
    """the checkpoint folder to write"""


def import_burst(folder: Path, size: str | None, out: Path) -> dict:
    path = folder / BURST_MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{folder} holds no burst (no {BURST_MANIFEST})")
    manifest = json.loads(path.read_text())
    models = {m["size"]: m for m in manifest["models"]}
    if size is None:
        size = min(models, key=lambda s: models[s]["scores"]["val"]["plan"])
    if size not in models:
        raise ValueError(f"the burst has no model {size!r}; it has {', '.join(models)}")
    m = models[size]
    cfg = DiTConfig.from_dict(m["config"])
    net = SlotDiT(cfg)
    state = read_shards(folder, m["shards"])
    net.load_state_dict({k: v.float() for k, v in state.items()})
    save_predictor(out, net, DiffusionConfig(**m["diffusion"]), make_text_encoder(**m["text"]),
                   LatentNorm.from_config({"latent_norm": m["latent_norm"]}, cfg.slot_dim),
                   m["latents"], steps=m["steps"], burst={"size": size, "folder": str(folder),
                                                          "scores": m["scores"],
                                                          "burst": manifest["burst"],
                                                          "device": manifest.get("device")})
    return m


def run(args: Args) -> int:
    try:
        m = import_burst(Path(args.burst), args.size, Path(args.out))
    except (ValueError, FileNotFoundError, ShardError, CheckpointError) as exc:
        raise SystemExit(f"import-burst: {exc}") from exc
    print(f"{m['size']} ({m['steps']} steps; validation plan error "
          f"{m['scores']['val']['plan']:.3f}) -> {args.out}")
    return 0
