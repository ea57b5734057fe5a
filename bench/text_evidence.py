"""Does SlotDiT's text evidence read the instruction? On the true future of held-out windows,
``agents.control.plan_quality.instruction_preference``: how often the diffusion classifier of
``Predictor.text_evidence`` scores a window's own instruction above another episode's, and the
mean evidence of each. The agent's ``select=text`` picks among sampled plans by this score.

    python bench/text_evidence.py [--predictor assets/checkpoints/slotdit_lt_block4_wide]
        [--latents data/latents/lt-block4-b2b-val-sq-clear30-slots.safetensors] [--every 9]
        [--out bench/results/text_evidence.json]
"""

from __future__ import annotations

import argparse
import json
import platform
from datetime import datetime, timezone
from pathlib import Path

import torch

from agents.control.plan_quality import instruction_preference
from agents.latents import Latents
from agents.slotdit.predictor import load_predictor
from sandbox.atomic import write_text_atomic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--predictor", default="assets/checkpoints/slotdit_lt_block4_wide")
    ap.add_argument("--latents",
                    default="data/latents/lt-block4-b2b-val-sq-clear30-slots.safetensors")
    ap.add_argument("--every", type=int, default=9, help="a window every N frames (default 9)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="bench/results/text_evidence.json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    scores = instruction_preference(load_predictor(args.predictor, 10),
                                    Latents.load(args.latents), args.every)
    scores.update(predictor=args.predictor, latents=args.latents, every=args.every,
                  machine=f"{platform.machine()}, {torch.get_num_threads()} threads",
                  date=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    text = json.dumps(scores, indent=2)
    print(text)
    write_text_atomic(Path(args.out), text + "\n")


if __name__ == "__main__":
    main()
