"""The staging folder: where shards are written, which are complete, and cleaning up after
killed writers (see :mod:`sandbox.dataset.format` for a shard's files)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from sandbox.dataset.format import STAGING


def shard_name(shard: int) -> str:
    return f"shard-{int(shard):05d}"


def staging_dir(root: str | os.PathLike) -> Path:
    return Path(root) / STAGING


def completed_shards(root: str | os.PathLike) -> list[int]:
    """Ids of the shards under ``root/staging`` that a writer closed, ascending."""
    out = []
    folder = staging_dir(root)
    if folder.is_dir():
        for p in folder.iterdir():
            if p.is_dir() and p.name.startswith("shard-") and p.name[6:].isdigit() \
                    and (p / "shard.json").is_file():
                out.append(int(p.name[6:]))
    return sorted(out)


def clean_staging(root: str | os.PathLike) -> list[Path]:
    """Delete what killed writers left under ``root/staging`` (``*.tmp`` folders and files);
    returns the removed paths. Completed shards stay."""
    removed = []
    folder = staging_dir(root)
    if not folder.is_dir():
        return removed
    for p in sorted(folder.iterdir()):
        if p.name.endswith(".tmp") or ".tmp." in p.name or p.name.endswith(".old"):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def load_shard(root: Path, shard: int) -> tuple[Path, dict[str, Any], pa.Table]:
    """A completed shard's folder, ``shard.json`` summary and ``episodes.parquet`` table."""
    folder = staging_dir(root) / shard_name(shard)
    if not (folder / "shard.json").is_file():
        if (folder.with_name(folder.name + ".tmp")).exists():
            raise FileNotFoundError(f"shard {shard} is incomplete ({folder.name}.tmp: its writer "
                                    "never closed); clean_staging() removes it")
        raise FileNotFoundError(f"shard {shard} not found: no {folder}/shard.json")
    summary = json.loads((folder / "shard.json").read_text())
    episodes = pq.read_table(folder / "episodes.parquet")
    return folder, summary, episodes
