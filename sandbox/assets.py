"""Where the shipped MJCF files, meshes and small checkpoints live (``assets/`` at the repo root)."""

from __future__ import annotations

from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"


def asset_path(*parts: str) -> Path:
    """Path of a shipped asset; raises FileNotFoundError naming the missing file."""
    path = ASSETS_DIR.joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(f"asset {path} is missing (looked under {ASSETS_DIR})")
    return path
