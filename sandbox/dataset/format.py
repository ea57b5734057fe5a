"""The dataset's on-disk format: LeRobot v3.0 plus sandbox extras, and its staged shards.

Constants, path templates and numbering shared by :mod:`sandbox.dataset.shard_writer` (which
writes staged shards), :mod:`sandbox.dataset.finalize` (which assembles the dataset from them)
and :mod:`sandbox.dataset.reader`.

Staging (per shard, written by one :class:`ShardWriter`)::

    staging/shard-00003.tmp/        while the writer runs (a killed writer leaves only this)
    staging/shard-00003/            after close(): the .tmp folder renamed in one step
        video.mp4                   every episode's frames back to back, constant frame rate,
                                    yuv420p, keyframe every ``gop`` frames, no B-frames
        data.parquet                LeRobot frame columns, one row group per episode;
                                    episode_index / index shard-local, task_index -1
        extras.parquet              per frame: episode_index, frame_index, index (shard-local),
                                    mask (PNG bytes of the (H, W) uint8 label image),
                                    object_states (list<float32>, n_objects * 4: x, y, z, yaw)
        episodes.parquet            per episode: seed, instruction, length, objects,
                                    object_info / meta (JSON), success, from/to_timestamp in
                                    video.mp4, and the camera's per-episode stats
        shard.json                  summary (counts, video parameters, GL backend)
        attempts.json               (the generator's shards) the attempts run, the seeds
                                    kept and failed; written before the rename, so a shard
                                    folder that exists is complete and summarised

Final layout (written by :func:`finalize`; ``k`` is a shard's position in the list given)::

    meta/info.json                  codebase_version "v3.0", features, totals, path templates,
                                    and "sandbox": provenance (GL backend, image size, codec,
                                    sandbox version, extras layout, ...)
    meta/stats.json                 per feature: min, max, mean, std, count, q01..q99
    meta/tasks.parquet              task_index, indexed (pandas) by the task string
    meta/episodes/chunk-000/file-000.parquet
                                    one row per episode (lerobot's columns, stats/* included)
    data/chunk-{k//1000:03d}/file-{k%1000:03d}.parquet
                                    shard k's rows, global episode_index / index / task_index
    videos/<camera_key>/chunk-{k//1000:03d}/file-{k%1000:03d}.mp4
                                    shard k's video (hard link of the staged file, else a copy)
    extras/episodes.parquet         per global episode_index: seed, instruction, task_index,
                                    length, success, objects (list<str>), object_info and meta
                                    (JSON strings), video from/to timestamps, file indices,
                                    source shard and shard-local episode
    extras/chunk-{k//1000:03d}/file-{k%1000:03d}.parquet
                                    per frame, one row group per episode: episode_index,
                                    frame_index, index (global), mask (PNG bytes, lossless),
                                    object_states (list<float32>, n_objects * 4)

Every file goes to a temporary name and is renamed when complete; ``meta/info.json`` goes last
and is removed first, so a folder with it is a finished dataset. Files under ``data/``,
``videos/``, ``extras/`` and ``meta/episodes/`` that the run did not write are removed.
``finalize`` leaves the staged shards in place (``remove_staging=True`` deletes them), and
running it again on them writes byte-identical files.
"""

from __future__ import annotations

import math
from fractions import Fraction

import pyarrow as pa

CODEBASE_VERSION = "v3.0"
DEFAULT_CAMERA_KEY = "observation.images.front"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
PIX_FMT = "yuv420p"
STAGING = "staging"
SHARD_ATTEMPTS = "attempts.json"
EXTRAS_VERSION = 1
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EXTRAS_PATH = "extras/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EXTRAS_EPISODES_PATH = "extras/episodes.parquet"

# Frame columns of the data parquet, besides observation.state and action (fixed-size lists).
SCALAR_COLUMNS = {
    "timestamp": pa.float32(),
    "frame_index": pa.int64(),
    "episode_index": pa.int64(),
    "index": pa.int64(),
    "task_index": pa.int64(),
    "next.done": pa.bool_(),
    "primitive_index": pa.int64(),
}


def chunk_file(k: int) -> tuple[int, int]:
    """The (chunk, file) indices of the dataset's k-th data / video / extras file."""
    return k // CHUNKS_SIZE, k % CHUNKS_SIZE


def fps_value(fps: float) -> int | float:
    """The frame rate as stored: an int where it is whole; positive and finite or raises."""
    fps = float(fps)
    if not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return int(fps) if fps.is_integer() else fps


def fps_fraction(fps: float) -> Fraction:
    return Fraction(fps).limit_denominator(1_000_000)
