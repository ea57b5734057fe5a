"""Write episodes as LeRobot v3.0: streamed shards first, one aggregation step at the end.

Each worker streams its episodes into one shard with :class:`ShardWriter`; when all shards are
done, :func:`finalize` builds the dataset from them. Neither needs lerobot (pyarrow + PyAV).

This module is the writing side's public surface; the work lives in one module per concern:

    sandbox.dataset.format        the on-disk layout: constants, path templates, numbering
    sandbox.dataset.staging       the staging folder: shard names, completed shards, cleanup
    sandbox.dataset.shard_writer  ShardWriter: one shard's video, data, extras, episodes
    sandbox.dataset.finalize      finalize: the dataset assembled from staged shards
    sandbox.dataset.meta          the metadata files (info.json, tasks, stats, episode tables)
    sandbox.dataset.stats         per-feature statistics, per episode and aggregated
    sandbox.dataset.encoding      cell encodings: JSON strings, PNG masks, Arrow list columns
    sandbox.dataset.atomic_files  atomic parquet writes and hard-linked videos
"""

from __future__ import annotations

from sandbox.dataset.encoding import decode_mask
from sandbox.dataset.finalize import finalize
from sandbox.dataset.format import (CHUNKS_SIZE, CODEBASE_VERSION, DATA_PATH,
                                    DEFAULT_CAMERA_KEY, EPISODES_PATH, EXTRAS_EPISODES_PATH,
                                    EXTRAS_PATH, EXTRAS_VERSION, PIX_FMT, STAGING, VIDEO_PATH)
from sandbox.dataset.shard_writer import ShardWriter
from sandbox.dataset.staging import clean_staging, completed_shards, shard_name, staging_dir

__all__ = [
    "CHUNKS_SIZE", "CODEBASE_VERSION", "DATA_PATH", "DEFAULT_CAMERA_KEY", "EPISODES_PATH",
    "EXTRAS_EPISODES_PATH", "EXTRAS_PATH", "EXTRAS_VERSION", "PIX_FMT", "STAGING", "VIDEO_PATH",
    "ShardWriter", "clean_staging", "completed_shards", "decode_mask", "finalize", "shard_name",
    "staging_dir",
]
