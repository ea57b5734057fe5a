"""Load a pretrained DINOv2 ViT from a local directory (no download, ever).

The directory is what ``transformers``' ``save_pretrained`` writes (``config.json`` and
``model.safetensors``), e.g. ``facebook/dinov2-base`` fetched once on a machine with internet and
copied over. The paper's encoder is ViT-B/14 (hidden 768, patch 14): 224x224 -> 16x16 patches.
"""

from __future__ import annotations

from pathlib import Path

from torch import nn


def load_dinov2(path: str | Path | None) -> nn.Module:
    if path is None:
        raise ValueError("the dinov2 encoder needs dinov2_path: a local folder with config.json "
                         "and model.safetensors (transformers' Dinov2Model.save_pretrained)")
    folder = Path(path)
    if not (folder / "config.json").is_file():
        raise FileNotFoundError(
            f"no DINOv2 weights at {folder}: expected config.json and model.safetensors from "
            f"transformers' save_pretrained (e.g. facebook/dinov2-base, copied here; nothing is "
            f"downloaded at run time)")
    # transformers takes seconds to import: only for the optional DINOv2 backbone
    from transformers import Dinov2Model

    return Dinov2Model.from_pretrained(str(folder), local_files_only=True)
