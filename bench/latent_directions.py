"""Where in the slot space do the things the agent needs live? Over the principal directions
of a latents file's slot vectors (one PCA for all slots), this measures each direction's share
of the slots' variance, of their frame-to-frame motion, and of what the IDM reads: the
IDM's squared sensitivity to the direction (the gradient of its action, on the file's
consecutive frame pairs) times the direction's motion variance. It also gives, for the two
``latent_norm`` maps of SlotDiT (``agents.slotdit.latent_norm``), the size of one step's
motion in each direction in the diffusion's units, where the noise is 1.

    python bench/latent_directions.py [--latents data/latents/lt-block4-b2b-val-sq-slots.safetensors]
        [--idm assets/checkpoints/idm_lt_block4_wide] [--out bench/results/latent_directions.json]
        [--figure docs/figures/latent_directions.png]
"""

from __future__ import annotations

import argparse
import json
import platform
from datetime import datetime, timezone
from pathlib import Path

import torch

from agents.idm.train import load_idm
from agents.latents import Latents
from agents.slotdit.latent_norm import LatentNorm
from sandbox.atomic import write_text_atomic


def consecutive(lat: Latents) -> torch.Tensor:
    """Indices t of frames whose next frame is in the same episode."""
    return torch.cat([torch.arange(lat.episode(e).start, lat.episode(e).stop - 1)
                      for e in range(lat.num_episodes)])


def directions(lat: Latents, idm) -> dict[str, list[float]]:
    norm = {k: LatentNorm.fit(lat.slots, k) for k in ("scale", "whiten")}
    basis = norm["whiten"].basis                          # PCA directions, largest first
    var = 1.0 / norm["whiten"].gain.double() ** 2         # up to the whitening floor
    t = consecutive(lat)
    delta = (lat.slots[t + 1] - lat.slots[t]) @ basis     # (N, S, D) per direction
    motion = delta.double().pow(2).mean((0, 1))
    pairs = torch.stack([lat.slots[t], lat.slots[t + 1]], 1).requires_grad_(True)
    out = idm(pairs)
    sens = torch.zeros(basis.shape[1], dtype=torch.float64)
    for a in range(out.shape[-1]):
        grad, = torch.autograd.grad(out[..., a].sum(), pairs, retain_graph=True)
        sens += (grad @ basis).double().pow(2).mean((0, 1, 2))
    read = sens * motion
    share = {"variance": var / var.sum(), "motion": motion / motion.sum(),
             "idm": read / read.sum()}
    # either map scales direction i by gain[i] (one scalar: the same gain for all)
    step = {f"step_in_{k}_units": motion.sqrt() * n.gain.double() for k, n in norm.items()}
    return {**{k: v.tolist() for k, v in share.items()}, **{k: v.tolist() for k, v in
                                                             step.items()}}


def figure(res: dict[str, list[float]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for key, label in (("variance", "share of the slots' variance"),
                       ("motion", "share of frame-to-frame motion"),
                       ("idm", "share of what the IDM reads")):
        axes[0].semilogy(res[key], label=label)
    axes[0].set_xlabel("principal direction (largest variance first)")
    axes[0].legend(fontsize=8)
    for key, label in (("step_in_scale_units", "latent_norm=scale (one scalar)"),
                       ("step_in_whiten_units", "latent_norm=whiten")):
        axes[1].semilogy(res[key], label=label)
    axes[1].set_xlabel("principal direction")
    axes[1].set_ylabel("one step's motion (diffusion noise = 1)")
    axes[1].legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--latents", default="data/latents/lt-block4-b2b-val-sq-slots.safetensors")
    p.add_argument("--idm", default="assets/checkpoints/idm_lt_block4_wide")
    p.add_argument("--out", default="bench/results/latent_directions.json")
    p.add_argument("--figure", default="docs/figures/latent_directions.png")
    args = p.parse_args()
    lat = Latents.load(args.latents)
    res = directions(lat, load_idm(args.idm))
    cum = {f"first_{k}": {key: round(sum(res[key][:k]), 3) for key in ("variance", "motion",
                                                                         "idm")}
           for k in (1, 8, 16, 32)}
    record = {"latents": args.latents, "idm": args.idm, "frames": int(lat.slots.shape[0]),
              "cumulative_share": cum, **res,
              "machine": f"{platform.machine()}, torch {torch.__version__}",
              "date": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    write_text_atomic(Path(args.out), json.dumps(record, indent=1) + "\n")
    figure(res, Path(args.figure), f"{args.latents}: principal directions of the slot vectors")
    print(json.dumps(cum, indent=1))


if __name__ == "__main__":
    main()
