"""How well does the IDM read actions off a SlotDiT's one-step denoised estimate? For windows of
a latents file (a clean first frame, as in sampling, and every other frame noised to one
level), each predictor's clean estimate ``x0 = sqrt(ab) x_k - sqrt(1 - ab) v`` is fed pair by
pair to the IDM, and the error of its standardised actions against the dataset's is averaged:
for the first pair (from the clean frame) and for all 9. This is what the IDM-consistency
term of ``train-slotdit --idm`` trains; ``agents eval-plans`` scores the sampled plans instead.

    python bench/denoised_actions.py --predictor P [P ...]
        [--latents data/latents/lt-block4-b2b-val-sq-clear30-slots.safetensors]
        [--idm assets/checkpoints/idm_lt_block4_wide] [--out bench/results/denoised_actions.json]
"""

from __future__ import annotations

import argparse
import json
import platform
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch

from agents.control.agent import plan_actions
from agents.idm.train import load_idm
from agents.latents import Latents
from agents.slotdit.predictor import TextCache, load_predictor
from agents.slotdit.train import _windows
from sandbox.atomic import write_text_atomic

LEVELS = (50, 100, 200, 300, 500)


@torch.no_grad()
def denoised_errors(pred, idm, lat: Latents, windows: int, seed: int) -> dict[str, dict]:
    win = pred.net.cfg.window
    rows = _windows(lat, win)
    pick = rows[np.random.default_rng(seed).integers(0, len(rows), windows)]
    starts = [int(lat.offsets[e]) + s for e, s in pick]
    z = pred.norm.encode(torch.stack([lat.slots[s:s + win] for s in starts]))
    acts = torch.stack([lat.actions[s:s + win - 1] for s in starts])
    want = idm.standardised(acts)
    tok, mask = TextCache(pred.text, lat.instructions)([lat.instructions[e] for e, _ in pick])
    def errors(x: torch.Tensor) -> dict[str, float]:       # slot-space windows -> errors
        err = ((plan_actions(idm.normalised, x[:, 0], x[:, 1:]) - want) ** 2).mean(-1)
        return {"first": round(float(err[:, 0].mean()), 4), "all": round(float(err.mean()), 4)}

    out = {"true slots": errors(pred.norm.decode(z))}
    for level in LEVELS:
        k = torch.full((windows, win), level)
        k[:, 0] = 0
        noise = torch.randn(z.shape, generator=torch.Generator().manual_seed(seed + 1))
        xk = pred.diffusion.q_sample(z, k, noise)
        out[str(level)] = errors(pred.norm.decode(
            pred.diffusion.x0_from_v(xk, k, pred.net(xk, k, tok, mask, None))))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--predictor", nargs="+", required=True, help="SlotDiT checkpoint folders")
    p.add_argument("--latents",
                   default="data/latents/lt-block4-b2b-val-sq-clear30-slots.safetensors")
    p.add_argument("--idm", default="assets/checkpoints/idm_lt_block4_wide")
    p.add_argument("--windows", type=int, default=128)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="bench/results/denoised_actions.json")
    args = p.parse_args()
    lat, idm = Latents.load(args.latents), load_idm(args.idm)
    res = {}
    for folder in args.predictor:
        res[folder] = denoised_errors(load_predictor(folder), idm, lat, args.windows, args.seed)
        print(folder, " | ".join(f"{'k' + k if k.isdigit() else k}: first {v['first']:.3f}, "
                                 f"all {v['all']:.3f}" for k, v in res[folder].items()))
    record = {"latents": args.latents, "idm": args.idm, "windows": args.windows,
              "seed": args.seed, "levels": list(LEVELS), "predictors": res,
              "machine": f"{platform.machine()}, torch {torch.__version__}",
              "date": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    write_text_atomic(Path(args.out), json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
