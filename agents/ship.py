"""Ship a trained checkpoint into ``assets/checkpoints/NAME``: the weights (optionally as
float16, loaded back into float32 parameters), ``config.json``, and ``manifest.json`` with what
a reader needs to trust it: method, data, seeds, steps and time, scores, the commands that
reproduce it, and the SHA-256 of the weights file's bytes (checked whenever it is loaded)."""

from __future__ import annotations

import json
import platform
from datetime import date
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from agents import checkpoint as ckpt
from sandbox.atomic import atomic_path, write_text_atomic


def ship(run: str | Path, dest: str | Path, commands: list[str], scores: dict[str, Any],
         dtype: str = "float32", notes: str = "") -> Path:
    run, dest = Path(run), Path(dest)
    meta = json.loads((run / ckpt.CONFIG).read_text())
    lineage = ckpt.lineage(meta)      # read first: dest may be the init's own folder
    dest.mkdir(parents=True, exist_ok=True)
    state = load_file(str(run / ckpt.WEIGHTS))
    if dtype == "float16":
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    elif dtype != "float32":
        raise ValueError(f"dtype must be float32 or float16, got {dtype!r}")
    with atomic_path(dest / ckpt.WEIGHTS) as tmp:
        save_file(state, str(tmp))
    write_text_atomic(dest / ckpt.CONFIG, json.dumps(meta, indent=2) + "\n")
    source = ckpt.data_source(meta)
    manifest = {
        "kind": meta["kind"], "method": meta.get("method", meta["kind"]),
        "task": source.get("task"), "image_size": source.get("image_size"),
        "framing": source.get("framing"), "dataset": source.get("dataset"),
        "trained_steps": lineage["trained_steps"],
        "training_wall_minutes": lineage["training_wall_minutes"],
        **({"fine_tuned_from": lineage["fine_tuned_from"]} if "fine_tuned_from" in lineage
           else {}),
        "data": {k: v for k, v in meta.items() if "data" in k or "latents" in k or k in
                 ("train_frames", "train_episodes", "windows", "train_transitions")},
        "seed": meta.get("config", {}).get("seed", meta.get("seed", 0)),
        "scores": scores, "reproduce": commands, "weights_dtype": dtype,
        ckpt.HASHES: ckpt.weights_hashes(dest),
        "machine": f"{platform.machine()}, 2 cores, torch {torch.__version__}",
        "date": date.today().isoformat(), "notes": notes,
    }
    write_text_atomic(dest / ckpt.MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return dest
