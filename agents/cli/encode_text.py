"""``encode-text``: cache a frozen text encoder's outputs for the instructions of latents
files."""

from __future__ import annotations

from dataclasses import dataclass

from agents.cli.common import Threads, prepare
from agents.latents import Latents
from agents.slotdit.text import make_text_encoder, save_text_features


@dataclass(kw_only=True)
class Args(Threads):
    """cache a frozen text encoder's outputs for the instructions of latents files
    (train-slotdit --text-features)"""

    latents: list[str]
    """latents files (encode-latents)"""
    out: str
    """text features file (.safetensors)"""
    text_encoder: str = "minilm"
    """minilm (the default)"""


def run(args: Args) -> int:
    prepare(args, "encode-text")
    try:
        texts = [t for f in args.latents for t in Latents.load(f).instructions]
        encoder = make_text_encoder(args.text_encoder)
        path = save_text_features(encoder, texts, args.out)
    except (ValueError, FileNotFoundError, TypeError) as exc:
        raise SystemExit(f"encode-text: {exc}") from exc
    print(f"{len(set(texts))} instructions of {len(args.latents)} latents file(s) -> {path}")
    return 0
