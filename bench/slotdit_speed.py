"""Time to generate 39 frames from one context frame (the paper's efficiency table).

For a network preset, the slot DiT (S slots a frame) and the same DiT on 256 tokens a frame (a
random latent of VAE size, 16x16 patches) generate 39 frames with SlotDiT's rollout (1 observed
frame + 9 generated, then 4 history + 6 generated: 6 windows), 50 DDIM steps, joint text and
history guidance (2 branches in one batch). Encoding (the first frame to slots) and decoding
(39 slot sets to frames) use the stage-1 model of the matching preset with random weights
(timing does not depend on the weights; the paper preset's encoder is a DINOv2 ViT-B/14).

Sampling is timed for real where it takes less than ``--budget-s``; otherwise the time of one
guided network call is measured (median of a few) and multiplied by the number of calls
(windows x DDIM steps), and the table says so. Usage::

    python bench/slotdit_speed.py --preset cpu --preset paper --out bench/results/slotdit_speed.json
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from datetime import date
from pathlib import Path

import torch

from agents.slotdit.diffusion import Diffusion, DiffusionConfig
from agents.slotdit.model import SlotDiT
from agents.slotdit.model import preset as dit_preset
from agents.slots.config import preset as slot_preset
from agents.slots.model import SlotModel

FRAMES = 39
VAE_TOKENS = 256


def _windows(frames: int, window: int, history: int) -> int:
    n, made = 0, 0
    while made < frames:
        made += window - (1 if n == 0 else history)
        n += 1
    return n


def _slot_model(name: str) -> SlotModel:
    if name == "paper":
        from transformers import Dinov2Config, Dinov2Model

        torch.manual_seed(0)
        backbone = Dinov2Model(Dinov2Config(hidden_size=768, num_hidden_layers=12,
                                            num_attention_heads=12, patch_size=14,
                                            image_size=224))
        return SlotModel(slot_preset("paper"), dinov2=backbone).eval()
    return SlotModel(slot_preset("cpu")).eval()


def _median_call(net, x, k, text, mask, null, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        net(x, k, text, mask, null)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


@torch.no_grad()
def bench_preset(name: str, budget_s: float, steps: int, repeats: int) -> dict:
    torch.manual_seed(0)
    slots = _slot_model(name)
    scfg = slots.cfg
    cfg = dit_preset(name, num_slots=scfg.num_slots, slot_dim=scfg.slot_dim)
    dcfg = DiffusionConfig(sampling_steps=steps, window=cfg.window)
    diffusion = Diffusion(dcfg)
    n_windows = _windows(FRAMES, cfg.window, dcfg.history)
    calls = n_windows * steps
    text = torch.randn(1, cfg.text_tokens, cfg.text_dim)
    mask = torch.ones(1, cfg.text_tokens, dtype=torch.bool)
    frame = torch.randint(0, 256, (1, 1, 3, 224, 224), dtype=torch.uint8)
    out = {"preset": name, "frames": FRAMES, "windows": n_windows, "ddim_steps": steps,
           "guidance": "text + history, 2 branches"}
    rows = {}
    for label, tokens in (("slot DiT", scfg.num_slots), ("VAE-latent DiT", VAE_TOKENS)):
        net = SlotDiT(cfg.with_(num_slots=tokens)).eval()
        params = sum(p.numel() for p in net.parameters())
        x = torch.randn(2, cfg.window, tokens, cfg.slot_dim)
        k = torch.randint(0, 1000, (2, cfg.window))
        null = torch.tensor([False, True])
        per_call = _median_call(net, x, k, text.expand(2, -1, -1), mask.expand(2, -1), null,
                                repeats)
        row = {"tokens_per_frame": tokens, "params_M": round(params / 1e6, 2),
               "per_call_ms": round(1000 * per_call, 2)}
        if per_call * calls <= budget_s:
            ctx = torch.randn(1, 1, tokens, cfg.slot_dim)
            t0 = time.perf_counter()
            diffusion.rollout(net, ctx, FRAMES, text, mask, generator=torch.Generator())
            row["sampling_s"], row["sampling"] = round(time.perf_counter() - t0, 3), "measured"
        else:
            row["sampling_s"] = round(per_call * calls, 1)
            row["sampling"] = f"per-call time x {calls} calls"
        if label == "slot DiT":
            t0 = time.perf_counter()
            z = slots.encode(frame)
            row["encode_s"] = round(time.perf_counter() - t0, 4)
            t0 = time.perf_counter()
            slots.decode(z.expand(1, FRAMES, -1, -1).contiguous())
            row["decode_s"] = round(time.perf_counter() - t0, 3)
            row["total_s"] = round(row["encode_s"] + row["sampling_s"] + row["decode_s"], 3)
        else:
            row["total_s"] = row["sampling_s"]
            row["note"] = "sampling only: no VAE encoder/decoder in this sandbox"
        row["fps"] = round(FRAMES / row["total_s"], 2)
        rows[label] = row
    out["rows"] = rows
    out["sampling_speedup"] = round(rows["VAE-latent DiT"]["sampling_s"] /
                                    rows["slot DiT"]["sampling_s"], 2)
    out["end_to_end_speedup_vs_sampling_only"] = round(rows["VAE-latent DiT"]["total_s"] /
                                                       rows["slot DiT"]["total_s"], 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", action="append", help="cpu and/or paper (default both)")
    ap.add_argument("--steps", type=int, default=50, help="DDIM steps")
    ap.add_argument("--budget-s", type=float, default=120.0,
                    help="run a rollout for real only if it should take less than this")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    result = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
              "threads": torch.get_num_threads(), "date": date.today().isoformat(),
              "torch": torch.__version__,
              "presets": [bench_preset(p, args.budget_s, args.steps, args.repeats)
                          for p in (args.preset or ["cpu", "paper"])]}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
