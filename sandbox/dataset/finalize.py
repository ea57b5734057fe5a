"""Assemble the LeRobot v3.0 dataset from completed staged shards (one file of each kind per
shard, global episode and frame numbering, metadata last); see :mod:`sandbox.dataset.format`.

Every file goes to a temporary name and is renamed when complete; ``meta/info.json`` goes last
and is removed first, so a folder with it is a finished dataset. Files under ``data/``,
``videos/``, ``extras/`` and ``meta/episodes/`` that the run did not write are removed.
``finalize`` leaves the staged shards in place (``remove_staging=True`` deletes them), and
running it again on them writes byte-identical files.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sandbox.atomic import remove_temporaries
from sandbox.faults import fault_point
from sandbox.dataset import meta
from sandbox.dataset.atomic_files import place_file, write_parquet_atomic
from sandbox.dataset.format import (DATA_PATH, EXTRAS_PATH, SCALAR_COLUMNS, VIDEO_PATH,
                                    chunk_file, fps_value)
from sandbox.dataset.staging import load_shard
from sandbox.dataset.stats import numeric_stats

# The summary keys every shard of one dataset shares.
_SHARED_KEYS = ("camera_key", "height", "width", "state_dim", "action_dim", "codec", "crf",
                "gop")


@dataclass(frozen=True)
class _Part:
    """One staged shard's contribution: it becomes the dataset's k-th files."""
    k: int
    shard: int
    folder: Path
    summary: dict[str, Any]
    episodes: pa.Table  # its kept episodes (all, or the first few under max_episodes)


@dataclass
class _Rows:
    """What the per-shard pass collects for the metadata files."""
    episodes: list[dict[str, Any]] = field(default_factory=list)   # meta/episodes
    extras: list[dict[str, Any]] = field(default_factory=list)     # extras/episodes
    stats: dict[str, list[dict[str, np.ndarray]]] = field(default_factory=dict)
    written: set[Path] = field(default_factory=set)
    n_episodes: int = 0
    n_frames: int = 0


def finalize(root: str | os.PathLike, shards: list[int], *, fps: float, robot_type: str,
             max_episodes: int | None = None, extra_info: dict | None = None,
             names: dict[str, list[str]] | None = None,
             remove_staging: bool = False) -> dict[str, Any]:
    """Build the LeRobot v3.0 dataset in ``root`` from completed staged ``shards`` (in order).

    ``max_episodes`` keeps the first N episodes in shard order. ``extra_info`` is merged into
    ``info["sandbox"]`` (provenance: GL backend, ...). ``names`` overrides the per-dimension
    names of ``observation.state`` / ``action``. Returns a summary dict.
    """
    root = Path(root)
    fps = fps_value(fps)
    if max_episodes is not None and max_episodes < 0:
        raise ValueError(f"max_episodes must be >= 0, got {max_episodes}")
    if len(set(shards)) != len(shards):
        raise ValueError(f"shards repeat: {shards}")
    plan = _plan(_load_checked(root, shards, fps), max_episodes)
    first = plan[0].summary
    camera_key = first["camera_key"]
    tasks: dict[str, int] = {}
    for part in plan:
        for instruction in part.episodes.column("instruction").to_pylist():
            tasks.setdefault(instruction, len(tasks))

    info_path = root / "meta" / "info.json"
    info_path.unlink(missing_ok=True)  # a folder with info.json is a finished dataset
    remove_temporaries(root / "meta")  # a killed finalize's (those below go with the stale)
    fault_point("finalize-begin")
    rows = _Rows()
    for part in plan:
        _add_part(root, part, tasks, camera_key, rows)
    rows.written.update(meta.write_episode_tables(root, rows.episodes, rows.extras, camera_key))
    fault_point("finalize-episodes")
    meta.write_tasks(root / "meta" / "tasks.parquet", list(tasks))
    fault_point("finalize-tasks")
    meta.write_stats(root, rows.stats)
    fault_point("finalize-stats")
    _remove_stale(root, rows.written)
    fault_point("finalize-stale")

    features = meta.features(first, meta.probe_video(plan[0].folder / "video.mp4"), fps,
                             names or {})
    gl = sorted({str(p.summary.get("gl_backend")) for p in plan})
    sandbox = meta.sandbox_info(first, gl, [p.shard for p in plan], extra_info)
    meta.write_info(info_path, meta.info_json(
        robot_type=robot_type, total_episodes=rows.n_episodes, total_frames=rows.n_frames,
        total_tasks=len(tasks), fps=fps, features=features, sandbox=sandbox))
    fault_point("finalize-info")
    if remove_staging:
        for part in plan:
            shutil.rmtree(part.folder)
    return {
        "root": str(root),
        "episodes": rows.n_episodes,
        "frames": rows.n_frames,
        "tasks": len(tasks),
        "files": len(plan),
        "shards": [p.shard for p in plan],
        "successes": int(sum(r["success"] for r in rows.extras)),
    }


def _load_checked(root: Path, shards: list[int],
                  fps: float) -> list[tuple[int, Path, dict[str, Any], pa.Table]]:
    """The shards with episodes, loaded, each checked against the first one and ``fps``."""
    loaded = [(s, *load_shard(root, s)) for s in shards]
    loaded = [item for item in loaded if item[2]["episodes"] > 0]
    if not loaded:
        raise ValueError("no episodes in the given shards")
    first = loaded[0][2]
    for s, _, summary, _ in loaded:
        if fps_value(summary["fps"]) != fps:
            raise ValueError(f"shard {s} was written at {summary['fps']} fps, finalize got {fps}")
        for key in _SHARED_KEYS:
            if summary[key] != first[key]:
                raise ValueError(f"shard {s} has {key}={summary[key]!r}, shard "
                                 f"{loaded[0][0]} has {first[key]!r}")
    return loaded


def _plan(loaded: list[tuple[int, Path, dict[str, Any], pa.Table]],
          max_episodes: int | None) -> list[_Part]:
    """Which episodes of which shard go in: the first ``max_episodes`` in shard order."""
    plan: list[_Part] = []
    remaining = max_episodes
    for s, folder, summary, eps in loaded:
        if remaining is not None:
            if remaining == 0:
                break
            eps = eps.slice(0, min(remaining, eps.num_rows))
            remaining -= eps.num_rows
        plan.append(_Part(len(plan), s, folder, summary, eps))
    if sum(p.episodes.num_rows for p in plan) == 0:
        raise ValueError("max_episodes=0 leaves no episodes")
    return plan


def _add_part(root: Path, part: _Part, tasks: dict[str, int], camera_key: str,
              rows: _Rows) -> None:
    """Write one shard's data, extras and video files; add its episodes to ``rows``."""
    chunk, file = chunk_file(part.k)
    eps, s = part.episodes, part.shard
    lengths = eps.column("length").to_pylist()
    task_ids = [tasks[t] for t in eps.column("instruction").to_pylist()]
    data_pf = pq.ParquetFile(part.folder / "data.parquet")
    extras_pf = pq.ParquetFile(part.folder / "extras.parquet")
    if data_pf.metadata.num_row_groups < eps.num_rows or \
            extras_pf.metadata.num_row_groups < eps.num_rows:
        raise ValueError(f"shard {s}: fewer row groups than episodes")

    ep_stats: list[dict[str, dict[str, np.ndarray]]] = []
    offsets: list[int] = []
    data_path = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
    write_parquet_atomic(data_path, _global_data_rows(
        data_pf, lengths, task_ids, rows.n_episodes, rows.n_frames, ep_stats, offsets, s),
        data_pf.schema_arrow)
    fault_point("finalize-data")
    extras_path = root / EXTRAS_PATH.format(chunk_index=chunk, file_index=file)
    write_parquet_atomic(extras_path, _global_extras_rows(extras_pf, rows.n_episodes, offsets),
                         extras_pf.schema_arrow)
    fault_point("finalize-extras")
    video_path = root / VIDEO_PATH.format(video_key=camera_key, chunk_index=chunk,
                                          file_index=file)
    place_file(part.folder / "video.mp4", video_path)
    fault_point("finalize-video")
    rows.written.update((data_path, extras_path, video_path))

    cols = {name: eps.column(name).to_pylist() for name in eps.column_names}
    for i in range(eps.num_rows):
        video_stats = {key: np.asarray(v) for key, v in
                       json.loads(cols["video_stats"][i]).items()}
        stats = {camera_key: video_stats, **ep_stats[i]}
        for name, st in stats.items():
            rows.stats.setdefault(name, []).append(st)
        rows.episodes.append(_episode_row(part, cols, i, rows.n_episodes + i, offsets[i],
                                          stats, camera_key))
        rows.extras.append(_extras_row(part, cols, i, rows.n_episodes + i, task_ids[i]))
    rows.n_episodes += eps.num_rows
    rows.n_frames += sum(lengths)


def _episode_row(part: _Part, cols: dict[str, list], i: int, gi: int, start: int,
                 stats: dict[str, dict[str, np.ndarray]], camera_key: str) -> dict[str, Any]:
    """Episode ``gi``'s row of ``meta/episodes`` (lerobot's columns, stats/* included)."""
    chunk, file = chunk_file(part.k)
    row = {
        "episode_index": gi,
        "tasks": [cols["instruction"][i]],
        "length": cols["length"][i],
        "data/chunk_index": chunk,
        "data/file_index": file,
        "dataset_from_index": start,
        "dataset_to_index": start + cols["length"][i],
        f"videos/{camera_key}/chunk_index": chunk,
        f"videos/{camera_key}/file_index": file,
        f"videos/{camera_key}/from_timestamp": cols["from_timestamp"][i],
        f"videos/{camera_key}/to_timestamp": cols["to_timestamp"][i],
    }
    for name, st in stats.items():
        for stat, value in st.items():
            row[f"stats/{name}/{stat}"] = np.asarray(value).tolist()
    row["meta/episodes/chunk_index"] = 0
    row["meta/episodes/file_index"] = 0
    return row


def _extras_row(part: _Part, cols: dict[str, list], i: int, gi: int,
                task_index: int) -> dict[str, Any]:
    """Episode ``gi``'s row of ``extras/episodes.parquet``."""
    chunk, file = chunk_file(part.k)
    return {
        "episode_index": gi,
        "seed": cols["seed"][i],
        "instruction": cols["instruction"][i],
        "task_index": task_index,
        "length": cols["length"][i],
        "success": cols["success"][i],
        "objects": cols["objects"][i],
        "object_info": cols["object_info"][i],
        "meta": cols["meta"][i],
        "from_timestamp": cols["from_timestamp"][i],
        "to_timestamp": cols["to_timestamp"][i],
        "data/file_index": file,
        "data/chunk_index": chunk,
        "extras/chunk_index": chunk,
        "extras/file_index": file,
        "source_shard": part.shard,
        "source_episode": cols["episode_index"][i],
    }


def _global_data_rows(pf: pq.ParquetFile, lengths: list[int], task_ids: list[int],
                      ep_offset: int, frame_offset: int, ep_stats: list, offsets: list[int],
                      shard: int) -> Iterator[pa.Table]:
    """A staged shard's data row groups with global episode_index / index / task_index; fills
    ``ep_stats`` (per-episode stats) and ``offsets`` (each episode's first global index)."""
    off = frame_offset
    for i, length in enumerate(lengths):
        table = pf.read_row_group(i)
        t = table.num_rows
        if t != length:
            raise ValueError(f"shard {shard} episode {i}: {t} rows, length {length}")
        for name, values in (("episode_index", np.full(t, ep_offset + i, np.int64)),
                             ("index", np.arange(off, off + t, dtype=np.int64)),
                             ("task_index", np.full(t, task_ids[i], np.int64))):
            table = table.set_column(table.schema.get_field_index(name), name, pa.array(values))
        stats = {}
        for name in ("observation.state", "action"):
            col = table.column(name).combine_chunks()
            stats[name] = numeric_stats(col.flatten().to_numpy().reshape(t, col.type.list_size))
        for name in SCALAR_COLUMNS:
            stats[name] = numeric_stats(table.column(name).to_numpy(zero_copy_only=False))
        ep_stats.append(stats)
        offsets.append(off)
        off += t
        yield table


def _global_extras_rows(pf: pq.ParquetFile, ep_offset: int,
                        offsets: list[int]) -> Iterator[pa.Table]:
    """A staged shard's extras row groups with global episode_index / index."""
    for i, start in enumerate(offsets):
        table = pf.read_row_group(i)
        t = table.num_rows
        for name, values in (("episode_index", np.full(t, ep_offset + i, np.int64)),
                             ("index", np.arange(start, start + t, dtype=np.int64))):
            table = table.set_column(table.schema.get_field_index(name), name, pa.array(values))
        yield table


def _remove_stale(root: Path, written: set[Path]) -> None:
    """Remove files a previous run left under the folders this one writes."""
    for top in ("data", "videos", "extras", "meta/episodes"):
        base = root / top
        if not base.is_dir():
            continue
        for p in sorted(base.rglob("*"), reverse=True):
            if p.is_file() or p.is_symlink():
                if p not in written:
                    p.unlink()
            elif p.is_dir() and not any(p.iterdir()):
                p.rmdir()
