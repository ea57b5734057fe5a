"""``compact-latents``: a compact latents cache, small enough to commit, from latents files.

The map (``agents.compact_map.CompactMap``) is fitted on the training files' slots and applied
to them and to the validation files; the folder gets ``train.safetensors``,
``val.safetensors`` (where validation files are given) and ``manifest.json``: the map's k and
the variance it keeps, each file's sha256, size, episodes and frames, the sources' sha256 and
the command that made it. ``train-slotdit`` and ``train-idm`` read the cache's files as any
latents."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from agents.checkpoint import file_sha256
from agents.cli.common import Threads, prepare
from agents.compact_map import CompactMap
from agents.latents import Latents
from sandbox.atomic import write_text_atomic
from sandbox.output_lock import OutputBusyError, output_lock

MANIFEST = "manifest.json"


@dataclass(kw_only=True)
class Args(Threads):
    """a compact latents cache (int8 values along k principal directions) from latents files"""

    latents: list[str]
    """training latents files (encode-latents, one slot model): the map is fitted on them"""
    val_latents: list[str] = field(default_factory=list)
    """validation latents files, compacted with the same map"""
    k: int = 16
    """principal directions kept per slot"""
    out: str
    """the cache's folder (must not hold a cache yet)"""


def _entry(path: Path, lat: Latents) -> dict:
    return {"file": path.name, "sha256": file_sha256(path), "bytes": path.stat().st_size,
            "episodes": lat.num_episodes, "frames": int(lat.slots.shape[0])}


def write_cache(latents: list[str], val_latents: list[str], k: int, out: Path,
                command: str) -> dict:
    """Fit the map, write the compact files and the manifest into ``out``; the manifest."""
    if (out / MANIFEST).exists():
        raise FileExistsError(f"{out} holds a cache already ({out / MANIFEST}); choose another "
                              f"--out or remove it")
    train = Latents.concat([Latents.load(f) for f in latents])
    if train.spec.get("representation") != "slots":
        raise ValueError(f"compact caches are for image slots; {latents[0]} holds "
                         f"{train.spec.get('representation')!r} latents")
    cmap = CompactMap.fit(train.slots, k)
    files = {"train": train.compacted(cmap)}
    if val_latents:
        files["val"] = Latents.concat([Latents.load(f) for f in val_latents]).compacted(cmap)
    manifest = {"k": cmap.k, "slot_dim": cmap.dim, "slots": int(train.slots.shape[1]),
                "explained_total": round(float(cmap.explained.sum()), 6),
                "map_sha256": cmap.to_spec()["sha256"],
                "sources": {str(f): file_sha256(f) for f in [*latents, *val_latents]},
                "command": command, "date": time.strftime("%Y-%m-%d"), "files": {}}
    for name, lat in files.items():
        path = lat.save(out / f"{name}.safetensors")
        manifest["files"][name] = _entry(path, lat)
    write_text_atomic(out / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest


def run(args: Args) -> int:
    prepare(args, "compact-latents")
    out = Path(args.out)
    try:
        with output_lock(out):
            manifest = write_cache(list(args.latents), list(args.val_latents), args.k, out,
                                   "python -m agents " + " ".join(sys.argv[1:]))
    except (ValueError, FileNotFoundError, FileExistsError, OutputBusyError) as exc:
        raise SystemExit(f"compact-latents: {exc}") from exc
    sizes = ", ".join(f"{n} {e['bytes'] / 2**20:.1f} MiB ({e['episodes']} episodes)"
                      for n, e in manifest["files"].items())
    print(f"k {manifest['k']} of {manifest['slot_dim']} values a slot keep "
          f"{100 * manifest['explained_total']:.2f}% of the variance; {sizes} -> {out}")
    return 0
