"""The dataset's metadata files, as :func:`sandbox.dataset.finalize.finalize` writes them:
``meta/info.json`` (features, totals, provenance), ``meta/tasks.parquet``, ``meta/stats.json``
and the per-episode tables ``meta/episodes/...`` and ``extras/episodes.parquet``."""

from __future__ import annotations

import json
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import av
import numpy as np
import pyarrow as pa

from sandbox.atomic import write_text_atomic
from sandbox.dataset.atomic_files import write_parquet_atomic
from sandbox.dataset.encoding import json_default, rows_to_table
from sandbox.dataset.format import (CHUNKS_SIZE, CODEBASE_VERSION, DATA_FILES_SIZE_IN_MB,
                                    DATA_PATH, EPISODES_PATH, EXTRAS_EPISODES_PATH, EXTRAS_PATH,
                                    EXTRAS_VERSION, VIDEO_FILES_SIZE_IN_MB, VIDEO_PATH)
from sandbox.dataset.stats import aggregate_stats, stats_to_json

EXTRAS_EPISODE_TYPES = {
    "episode_index": pa.int64(), "seed": pa.int64(), "instruction": pa.string(),
    "task_index": pa.int64(), "length": pa.int64(), "success": pa.bool_(),
    "objects": pa.list_(pa.string()), "object_info": pa.string(), "meta": pa.string(),
    "from_timestamp": pa.float64(), "to_timestamp": pa.float64(),
    "data/file_index": pa.int64(), "data/chunk_index": pa.int64(),
    "extras/chunk_index": pa.int64(), "extras/file_index": pa.int64(),
    "source_shard": pa.int64(), "source_episode": pa.int64(),
}


def episode_types(camera_key: str) -> dict[str, pa.DataType]:
    """Column types of ``meta/episodes`` (the ``stats/*`` columns are inferred)."""
    return {
        "episode_index": pa.int64(), "tasks": pa.list_(pa.string()), "length": pa.int64(),
        "data/chunk_index": pa.int64(), "data/file_index": pa.int64(),
        "dataset_from_index": pa.int64(), "dataset_to_index": pa.int64(),
        f"videos/{camera_key}/chunk_index": pa.int64(),
        f"videos/{camera_key}/file_index": pa.int64(),
        f"videos/{camera_key}/from_timestamp": pa.float64(),
        f"videos/{camera_key}/to_timestamp": pa.float64(),
        "meta/episodes/chunk_index": pa.int64(), "meta/episodes/file_index": pa.int64(),
    }


def write_episode_tables(root: Path, episode_rows: list[dict[str, Any]],
                         extras_rows: list[dict[str, Any]], camera_key: str) -> list[Path]:
    """``meta/episodes/chunk-000/file-000.parquet`` and ``extras/episodes.parquet``."""
    ep_table = rows_to_table(episode_rows, episode_types(camera_key))
    episodes_path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    write_parquet_atomic(episodes_path, [ep_table], ep_table.schema)
    ex_table = rows_to_table(extras_rows, EXTRAS_EPISODE_TYPES)
    extras_episodes_path = root / EXTRAS_EPISODES_PATH
    write_parquet_atomic(extras_episodes_path, [ex_table], ex_table.schema)
    return [episodes_path, extras_episodes_path]


def write_tasks(path: Path, tasks: list[str]) -> None:
    """What pandas writes for DataFrame({"task_index"}, index=Index(tasks, name="task"))."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), type=pa.int64()),
                      "task": pa.array(tasks, type=pa.string())})
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
    write_parquet_atomic(path, [table], table.schema)


def write_stats(root: Path, per_episode: dict[str, list[dict[str, np.ndarray]]]) -> None:
    """``meta/stats.json``: each feature's per-episode stats aggregated."""
    stats = {name: stats_to_json(aggregate_stats(eps)) for name, eps in per_episode.items()}
    (root / "meta").mkdir(parents=True, exist_ok=True)
    write_text_atomic(root / "meta" / "stats.json", json.dumps(stats, indent=4) + "\n")


def write_info(path: Path, info: dict[str, Any]) -> None:
    write_text_atomic(path, json.dumps(info, indent=4, default=json_default) + "\n")


def sandbox_version() -> str:
    try:
        return version("slotdit-sandbox")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def probe_video(path: Path) -> dict[str, Any]:
    """The codec, pixel format and frame size of a video file's first stream."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {"codec": stream.codec_context.name, "pix_fmt": stream.codec_context.pix_fmt,
                "height": stream.codec_context.height, "width": stream.codec_context.width}


def _feature_names(n: int, prefix: str) -> list[str]:
    return [f"{prefix}_{i}" for i in range(n)]


def features(shard: dict[str, Any], video: dict[str, Any], fps: float,
             names: dict[str, list[str]]) -> dict[str, Any]:
    """info.json's features, from the first shard's summary and its probed video."""
    h, w = shard["height"], shard["width"]
    state_dim, action_dim = shard["state_dim"], shard["action_dim"]
    return {
        shard["camera_key"]: {
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": h,
                "video.width": w,
                "video.codec": video.get("codec", shard["codec"]),
                "video.pix_fmt": video.get("pix_fmt", shard["pix_fmt"]),
                "video.fps": fps,
                "video.channels": 3,
                "video.g": shard["gop"],
                "video.crf": shard["crf"],
                "has_audio": False,
                "is_depth_map": False,
            },
        },
        "observation.state": {"dtype": "float32", "shape": [state_dim],
                              "names": names.get("observation.state",
                                                 _feature_names(state_dim, "state"))},
        "action": {"dtype": "float32", "shape": [action_dim],
                   "names": names.get("action", _feature_names(action_dim, "action"))},
        "next.done": {"dtype": "bool", "shape": [1], "names": None},
        "primitive_index": {"dtype": "int64", "shape": [1], "names": None},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }


def sandbox_info(shard: dict[str, Any], gl_backends: list[str], shards: list[int],
                 extra_info: dict | None) -> dict[str, Any]:
    """info.json's "sandbox": provenance and the extras layout; ``extra_info`` merged in."""
    return {
        "sandbox_version": sandbox_version(),
        "gl_backend": gl_backends[0] if len(gl_backends) == 1 else gl_backends,
        "image_size": [shard["height"], shard["width"]],
        "camera_key": shard["camera_key"],
        "codec": shard["codec"],
        "crf": shard["crf"],
        "gop": shard["gop"],
        "pix_fmt": shard["pix_fmt"],
        "shards": shards,
        "extras": {
            "version": EXTRAS_VERSION,
            "episodes_path": EXTRAS_EPISODES_PATH,
            "frames_path": EXTRAS_PATH,
            "mask": "PNG-encoded (H, W) uint8 labels: 0 background, i+1 = objects[i], 255 = robot",
            "object_states": "list<float32> of n_objects*4: x, y, z, yaw per object",
        },
        **(extra_info or {}),
    }


def info_json(*, robot_type: str, total_episodes: int, total_frames: int, total_tasks: int,
              fps: float, features: dict[str, Any],
              sandbox: dict[str, Any]) -> dict[str, Any]:
    """``meta/info.json``'s content (LeRobot v3.0 keys, then "sandbox")."""
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": total_episodes,
        "total_frames": total_frames,
        "total_tasks": total_tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{total_episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features,
        "sandbox": sandbox,
    }
