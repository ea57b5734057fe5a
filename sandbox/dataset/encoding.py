"""How values are stored in the dataset's cells: JSON strings, PNG masks, Arrow list columns."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa


def json_default(obj: Any) -> Any:
    """``json.dumps``'s ``default`` for numpy values, sets, tuples and paths."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def dumps(obj: Any) -> str:
    """A JSON string cell: sorted keys, numpy values as plain numbers."""
    return json.dumps(obj, sort_keys=True, default=json_default, ensure_ascii=False)


def encode_mask(mask: np.ndarray) -> bytes:
    """An (H, W) uint8 label image as PNG bytes (lossless)."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(mask, dtype=np.uint8),
                           [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("PNG encoding of a mask failed")
    return buf.tobytes()


def decode_mask(data: bytes) -> np.ndarray:
    """The (H, W) uint8 label image stored as PNG bytes in an extras parquet."""
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError("a mask is not valid PNG data")
    return img


def fixed_list(values: np.ndarray) -> pa.Array:
    """(T, n) float32 rows as fixed_size_list<float32>[n]."""
    values = np.ascontiguousarray(values)
    n = values.shape[1] if values.ndim == 2 else 1
    flat = pa.array(values.reshape(-1), type=pa.float32())
    return pa.FixedSizeListArray.from_arrays(flat, n)


def var_list(values: np.ndarray) -> pa.Array:
    """(T, k) float32 rows as list<float32> (k may differ between episodes)."""
    t, k = values.shape
    offsets = pa.array(np.arange(t + 1, dtype=np.int32) * k, type=pa.int32())
    return pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1), type=pa.float32()))


def rows_to_table(rows: list[dict[str, Any]], types: dict[str, pa.DataType]) -> pa.Table:
    """Row dicts (all with the first row's keys) as a table; ``types`` fixes column types."""
    columns = {}
    for name in rows[0]:
        values = [r[name] for r in rows]
        columns[name] = pa.array(values, type=types.get(name))
    return pa.table(columns)
