"""Placing the dataset's files atomically: parquet written under a temporary name, videos
hard-linked (else copied) from the staged shards; then renamed into place."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from sandbox.atomic import atomic_path


def write_parquet_atomic(path: Path, tables: Iterable[pa.Table], schema: pa.Schema) -> None:
    """Write ``tables`` to ``path``, each as its own row group; temp name, then rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        writer = pq.ParquetWriter(str(tmp), schema, compression="snappy")
        try:
            for table in tables:
                if table.num_rows:
                    writer.write_table(table, row_group_size=table.num_rows)
        finally:
            writer.close()


def place_file(src: Path, dst: Path) -> None:
    """``dst`` becomes the contents of ``src`` (hard link, else copy), atomically."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp:
        tmp.unlink(missing_ok=True)
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)
