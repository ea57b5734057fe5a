"""Read a dataset written by :mod:`sandbox.dataset.writer` (LeRobot v3.0 + sandbox extras).

Only pyarrow and PyAV (cv2 for resizing and PNG masks). Frames are decoded from the episode's
mp4 at ``from_timestamp + frame_index / fps``: seek to the keyframe at or before the first
wanted frame, then decode forward; one open container is kept per video file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Self

import av
import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sandbox.dataset.encoding import decode_mask
from sandbox.dataset.format import CODEBASE_VERSION, EXTRAS_EPISODES_PATH, EXTRAS_PATH
from sandbox.framing import LEGACY_FRAMING

TOLERANCE_S = 1e-4  # lerobot's default timestamp tolerance

TABLE_COLUMNS = {
    "state": "observation.state",
    "action": "action",
    "timestamp": "timestamp",
    "frame_index": "frame_index",
    "index": "index",
    "episode_index": "episode_index",
    "task_index": "task_index",
    "next.done": "next.done",
    "primitive_index": "primitive_index",
}


class DatasetError(ValueError):
    """The folder is not a readable sandbox dataset."""


def _column_to_numpy(col: pa.ChunkedArray | pa.Array) -> np.ndarray:
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    if pa.types.is_fixed_size_list(col.type):
        return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)
    if pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        return np.array([np.asarray(v, dtype=np.float32) for v in col.to_pylist()])
    return col.to_numpy(zero_copy_only=False)


class _VideoCursor:
    """An open container plus where its decoder stands."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.container = av.open(str(path))
        self.stream = self.container.streams.video[0]
        self.time_base = float(self.stream.time_base)
        self.frames = None  # decode generator
        self.last_time: float | None = None  # time of the last decoded frame
        self.last_image: np.ndarray | None = None  # its pixels, when converted

    def seek(self, t: float) -> None:
        self.container.seek(max(0, round(t / self.time_base)), stream=self.stream,
                            backward=True, any_frame=False)
        self.frames = self.container.decode(self.stream)
        self.last_time = self.last_image = None

    def close(self) -> None:
        self.container.close()


class SandboxDataset:
    """Episodes of a finalised dataset folder (``meta/info.json`` and what it points to)."""

    def __init__(self, root: str | os.PathLike) -> None:
        root = Path(root)
        self.root = root
        if not root.exists():
            raise FileNotFoundError(f"dataset folder {root} does not exist")
        if not root.is_dir():
            raise NotADirectoryError(f"dataset path {root} is not a folder")
        info_path = root / "meta" / "info.json"
        if not info_path.is_file():
            staged = (root / "staging").is_dir()
            raise DatasetError(
                f"{root} is not a finished dataset: meta/info.json is missing"
                + (" (it has staged shards: run finalize)" if staged else ""))
        try:
            self.info: dict[str, Any] = json.loads(info_path.read_text())
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{info_path} is not valid JSON: {exc}") from exc
        version = self.info.get("codebase_version")
        if version != CODEBASE_VERSION:
            raise DatasetError(f"{info_path}: codebase_version {version!r}, this reader reads "
                               f"{CODEBASE_VERSION!r}")
        for key in ("fps", "features", "data_path", "video_path", "total_episodes"):
            if key not in self.info:
                raise DatasetError(f"{info_path} has no {key!r}")
        video_keys = [k for k, f in self.info["features"].items() if f.get("dtype") == "video"]
        if not video_keys:
            raise DatasetError(f"{info_path} declares no video feature")
        self.camera_key: str = video_keys[0]
        self.fps = self.info["fps"]

        self._episodes_meta = self._read_rows(root / "meta" / "episodes", "meta/episodes")
        extras_path = root / EXTRAS_EPISODES_PATH
        if not extras_path.is_file():
            raise DatasetError(f"{root} has no {EXTRAS_EPISODES_PATH} (not a sandbox dataset?)")
        extras = pq.read_table(extras_path).to_pylist()
        by_index = {r["episode_index"]: r for r in extras}
        self._extras = []
        for i, row in enumerate(self._episodes_meta):
            if row["episode_index"] != i:
                raise DatasetError(f"meta/episodes: episode_index {row['episode_index']} at "
                                   f"row {i} (must be 0..N-1 in order)")
            if i not in by_index:
                raise DatasetError(f"{EXTRAS_EPISODES_PATH} has no row for episode {i}")
            self._extras.append(by_index[i])
        if len(self._episodes_meta) != self.info["total_episodes"]:
            raise DatasetError(f"info.json says {self.info['total_episodes']} episodes, "
                               f"meta/episodes has {len(self._episodes_meta)}")

        tasks_path = root / "meta" / "tasks.parquet"
        if not tasks_path.is_file():
            raise DatasetError(f"{root} has no meta/tasks.parquet")
        tasks = pq.read_table(tasks_path)
        order = np.argsort(tasks.column("task_index").to_numpy())
        self.tasks: list[str] = [tasks.column("task").to_pylist()[i] for i in order]

        # Row group of each episode in its data / extras file (position among the file's eps).
        self._row_group: list[int] = []
        seen: dict[tuple[int, int], int] = {}
        for row in self._episodes_meta:
            key = (row["data/chunk_index"], row["data/file_index"])
            self._row_group.append(seen.get(key, 0))
            seen[key] = seen.get(key, 0) + 1
        self._parquet: dict[Path, pq.ParquetFile] = {}
        self._videos: dict[Path, _VideoCursor] = {}

    @staticmethod
    def _read_rows(folder: Path, what: str) -> list[dict[str, Any]]:
        files = sorted(folder.glob("chunk-*/file-*.parquet"))
        if not files:
            raise DatasetError(f"{folder} has no parquet files ({what})")
        rows: list[dict[str, Any]] = []
        for f in files:
            table = pq.read_table(f)
            keep = [c for c in table.column_names if not c.startswith("stats/")]
            rows.extend(table.select(keep).to_pylist())
        rows.sort(key=lambda r: r["episode_index"])
        return rows

    # ----------------------------------------------------------------------- whole dataset

    def __len__(self) -> int:
        return self.num_episodes

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for cursor in self._videos.values():
            cursor.close()
        self._videos.clear()
        self._parquet.clear()

    @property
    def num_episodes(self) -> int:
        return len(self._episodes_meta)

    @property
    def framing(self) -> str:
        """How frames at another aspect than the camera's own were framed
        (``sandbox.render.FRAMINGS``); ``crop`` for datasets from before it was recorded."""
        return self.info.get("sandbox", {}).get("sandbox", {}).get("framing") or LEGACY_FRAMING

    @property
    def num_frames(self) -> int:
        return int(self.info.get("total_frames", sum(r["length"] for r in self._episodes_meta)))

    @property
    def episodes(self) -> list[dict[str, Any]]:
        """One dict per episode: lerobot's episode row (no stats) plus the sandbox's fields."""
        out = []
        for meta, extra in zip(self._episodes_meta, self._extras):
            row = dict(meta)
            row.update({k: v for k, v in extra.items() if k not in row})
            row["object_info"] = json.loads(extra["object_info"])
            row["meta"] = json.loads(extra["meta"])
            out.append(row)
        return out

    @property
    def stats(self) -> dict[str, Any]:
        return json.loads((self.root / "meta" / "stats.json").read_text())

    # ------------------------------------------------------------------------ per episode

    def _check(self, e: int) -> int:
        if isinstance(e, (bool, np.bool_)) or not isinstance(e, (int, np.integer)):
            raise TypeError(f"episode index must be an int, got {type(e).__name__}")
        e = int(e)
        if not 0 <= e < self.num_episodes:
            raise IndexError(f"episode {e} out of range: {self.root} has {self.num_episodes} "
                             f"episodes (0..{self.num_episodes - 1})")
        return e

    def instruction(self, e: int) -> str:
        return self._extras[self._check(e)]["instruction"]

    def seed(self, e: int) -> int:
        return int(self._extras[self._check(e)]["seed"])

    def length(self, e: int) -> int:
        return int(self._episodes_meta[self._check(e)]["length"])

    def objects(self, e: int) -> list[str]:
        return list(self._extras[self._check(e)]["objects"])

    def object_info(self, e: int) -> dict:
        return json.loads(self._extras[self._check(e)]["object_info"])

    def success(self, e: int) -> bool:
        return bool(self._extras[self._check(e)]["success"])

    def meta(self, e: int) -> dict:
        return json.loads(self._extras[self._check(e)]["meta"])

    def _pf(self, path: Path) -> pq.ParquetFile:
        if path not in self._parquet:
            if not path.is_file():
                raise DatasetError(f"missing file {path}")
            self._parquet[path] = pq.ParquetFile(path)
        return self._parquet[path]

    def _episode_rows(self, path: Path, e: int, columns: list[str] | None = None) -> pa.Table:
        """Episode ``e``'s rows of a per-frame parquet (its row group, else filtered)."""
        pf = self._pf(path)
        rg, length = self._row_group[e], self.length(e)
        if rg < pf.metadata.num_row_groups and pf.metadata.row_group(rg).num_rows == length:
            table = pf.read_row_group(rg, columns=columns)
            if columns is None or "episode_index" in columns:
                first = table.column("episode_index")[0].as_py()
                if first == e:
                    return table
        table = pq.read_table(path, columns=columns, filters=[("episode_index", "=", e)])
        if table.num_rows != length:
            raise DatasetError(f"{path}: episode {e} has {table.num_rows} rows, length {length}")
        return table

    def table(self, e: int) -> dict[str, np.ndarray]:
        """Episode ``e``'s frame columns: state (T, S), action (T, A), timestamp, frame_index,
        index, episode_index, task_index, next.done, primitive_index."""
        e = self._check(e)
        row = self._episodes_meta[e]
        path = self.root / self.info["data_path"].format(chunk_index=row["data/chunk_index"],
                                                         file_index=row["data/file_index"])
        table = self._episode_rows(path, e)
        return {name: _column_to_numpy(table.column(col)) for name, col in TABLE_COLUMNS.items()
                if col in table.column_names}

    def _extras_table(self, e: int, columns: list[str]) -> pa.Table:
        extra = self._extras[e]
        path = self.root / EXTRAS_PATH.format(chunk_index=extra["extras/chunk_index"],
                                              file_index=extra["extras/file_index"])
        return self._episode_rows(path, e, ["episode_index", *columns])

    def masks(self, e: int, indices: Sequence[int] | None = None) -> np.ndarray:
        """(n, H, W) uint8 labels (0 background, i+1 = objects(e)[i]), exactly as written."""
        e = self._check(e)
        idx = self._indices(e, indices)
        col = self._extras_table(e, ["mask"]).column("mask")
        if len(idx) == 0:
            h, w = self.info["features"][self.camera_key]["shape"][:2]
            return np.zeros((0, h, w), np.uint8)
        return np.stack([decode_mask(col[int(i)].as_py()) for i in idx])

    def object_states(self, e: int) -> np.ndarray:
        """(T, n_objects, 4) float32: x, y, z, yaw per object."""
        e = self._check(e)
        col = self._extras_table(e, ["object_states"]).column("object_states").combine_chunks()
        n = len(self.objects(e))
        values = col.flatten().to_numpy(zero_copy_only=False).astype(np.float32, copy=False)
        return values.reshape(len(col), n, 4)

    def _indices(self, e: int, indices: Sequence[int] | None) -> np.ndarray:
        length = self.length(e)
        if indices is None:
            return np.arange(length)
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        bad = idx[(idx < 0) | (idx >= length)]
        if len(bad):
            raise IndexError(f"frame index {int(bad[0])} out of range for episode {e} "
                             f"(length {length})")
        return idx

    def video_path(self, e: int) -> Path:
        e = self._check(e)
        row = self._episodes_meta[e]
        key = self.camera_key
        return self.root / self.info["video_path"].format(
            video_key=key, chunk_index=row[f"videos/{key}/chunk_index"],
            file_index=row[f"videos/{key}/file_index"])

    def frames(self, e: int, indices: Sequence[int] | None = None,
               size: tuple[int, int] | None = None) -> np.ndarray:
        """(n, H, W, 3) uint8 RGB frames of episode ``e`` (all, or the given frame indices, in
        the order given). ``size=(height, width)`` resizes with cv2.INTER_AREA."""
        e = self._check(e)
        idx = self._indices(e, indices)
        feature = self.info["features"][self.camera_key]
        h, w = feature["shape"][:2]
        out_h, out_w = (h, w) if size is None else (int(size[0]), int(size[1]))
        out = np.empty((len(idx), out_h, out_w, 3), dtype=np.uint8)
        if len(idx) == 0:
            return out
        from_ts = float(self._episodes_meta[e][f"videos/{self.camera_key}/from_timestamp"])
        fps = float(self.fps)
        gop = int(feature.get("info", {}).get("video.g") or 2)
        order = np.unique(idx)
        decoded = self._decode(self.video_path(e), [from_ts + i / fps for i in order], fps, gop)
        lookup = dict(zip(order.tolist(), decoded))
        for j, i in enumerate(idx.tolist()):
            img = lookup[i]
            if size is not None and img.shape[:2] != (out_h, out_w):
                img = cv2.resize(img, (out_w, out_h), interpolation=cv2.INTER_AREA)
            out[j] = img
        return out

    def _decode(self, path: Path, times: list[float], fps: float, gop: int) -> list[np.ndarray]:
        """Frames at ascending ``times`` (s) of the video at ``path``."""
        if path not in self._videos:
            if not path.is_file():
                raise DatasetError(f"missing video file {path}")
            self._videos[path] = _VideoCursor(path)
        cur = self._videos[path]
        ahead = (gop + 1) / fps  # farther than this: seeking beats decoding through
        out = []
        for t in times:
            if cur.last_image is not None and abs(cur.last_time - t) <= TOLERANCE_S:
                out.append(cur.last_image)
                continue
            if cur.frames is None or cur.last_time is None or t < cur.last_time \
                    or t > cur.last_time + ahead:
                cur.seek(t)
            found = None
            for frame in cur.frames:
                if frame.pts is None:
                    continue
                ft = frame.pts * cur.time_base
                cur.last_time, cur.last_image = ft, None
                if ft < t - TOLERANCE_S:
                    continue
                if abs(ft - t) > TOLERANCE_S:
                    raise DatasetError(f"{path}: no frame at {t:.6f} s (next is at {ft:.6f} s)")
                found = frame.to_ndarray(format="rgb24")
                cur.last_image = found
                break
            if found is None:
                cur.frames = None
                raise DatasetError(f"{path}: no frame at {t:.6f} s (video ends before)")
            out.append(found)
        return out
