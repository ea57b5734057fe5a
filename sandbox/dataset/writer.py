"""Write episodes as LeRobot v3.0: streamed shards first, one aggregation step at the end.

Each worker streams its episodes into one shard with :class:`ShardWriter`; when all shards are
done, :func:`finalize` builds the dataset from them. Neither needs lerobot (pyarrow + PyAV).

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

import json
import math
import os
import shutil
from collections.abc import Iterable, Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any, Self

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sandbox.atomic import atomic_path, write_text_atomic
from sandbox.dataset.record import EpisodeRecord

CODEBASE_VERSION = "v3.0"
DEFAULT_CAMERA_KEY = "observation.images.front"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
PIX_FMT = "yuv420p"
STAGING = "staging"
EXTRAS_VERSION = 1
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = ("q01", "q10", "q50", "q90", "q99")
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


# ------------------------------------------------------------------------------------ helpers


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _dumps(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=_json_default, ensure_ascii=False)


def _fps_value(fps: float) -> int | float:
    fps = float(fps)
    if not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return int(fps) if fps.is_integer() else fps


def _fps_fraction(fps: float) -> Fraction:
    return Fraction(fps).limit_denominator(1_000_000)


def _chunk_file(k: int) -> tuple[int, int]:
    return k // CHUNKS_SIZE, k % CHUNKS_SIZE


def _numeric_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """lerobot's per-episode stats of an (N, ...) array over axis 0 (scalars become (1,))."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    stats = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([len(x)], dtype=np.int64),
    }
    qs = np.quantile(x, QUANTILES, axis=0)
    for key, q in zip(QUANTILE_KEYS, qs):
        stats[key] = q
    return stats


def _sample_indices(n: int) -> np.ndarray:
    """lerobot's image-stats sampling: up to ~n^0.75 (100..10000) evenly spaced frames."""
    num = n if n < 100 else max(100, min(int(n ** 0.75), 10_000))
    return np.round(np.linspace(0, n - 1, num)).astype(int)


def _image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel stats of sampled frames scaled to 0..1, shaped (3, 1, 1) like lerobot's."""
    sample = frames[_sample_indices(len(frames))]
    h, w = sample.shape[1:3]
    if max(h, w) >= 300:  # lerobot's auto_downsample_height_width
        step = int(w / 150) if w > h else int(h / 150)
        sample = sample[:, ::step, ::step]
    x = sample.reshape(-1, 3).astype(np.float64) / 255.0
    stats = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
    }
    qs = np.quantile(x, QUANTILES, axis=0)
    for key, q in zip(QUANTILE_KEYS, qs):
        stats[key] = q
    stats = {k: v.reshape(3, 1, 1) for k, v in stats.items()}
    stats["count"] = np.array([len(sample)], dtype=np.int64)
    return stats


def _aggregate_stats(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """lerobot's aggregation: exact min/max/mean/std (parallel variance), count-weighted
    quantiles."""
    counts = np.array([s["count"][0] for s in per_episode], dtype=np.float64)
    total = counts.sum()
    shape = (-1,) + (1,) * np.asarray(per_episode[0]["mean"]).ndim
    w = counts.reshape(shape)
    means = np.stack([s["mean"] for s in per_episode])
    variances = np.stack([np.square(s["std"]) for s in per_episode])
    mean = (means * w).sum(axis=0) / total
    var = ((variances + np.square(means - mean)) * w).sum(axis=0) / total
    out = {
        "min": np.min(np.stack([s["min"] for s in per_episode]), axis=0),
        "max": np.max(np.stack([s["max"] for s in per_episode]), axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([int(total)], dtype=np.int64),
    }
    for key in QUANTILE_KEYS:
        out[key] = (np.stack([s[key] for s in per_episode]) * w).sum(axis=0) / total
    return out


def _stats_to_json(stats: dict[str, np.ndarray]) -> dict[str, Any]:
    return {k: np.asarray(v).tolist() for k, v in stats.items()}


def _encode_mask(mask: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(mask, dtype=np.uint8),
                           [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise RuntimeError("PNG encoding of a mask failed")
    return buf.tobytes()


def decode_mask(data: bytes) -> np.ndarray:
    """The (H, W) uint8 label image stored as PNG bytes in an extras parquet."""
    import cv2

    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError("a mask is not valid PNG data")
    return img


def _fixed_list(values: np.ndarray) -> pa.Array:
    """(T, n) float32 rows as fixed_size_list<float32>[n]."""
    values = np.ascontiguousarray(values)
    n = values.shape[1] if values.ndim == 2 else 1
    flat = pa.array(values.reshape(-1), type=pa.float32())
    return pa.FixedSizeListArray.from_arrays(flat, n)


def _var_list(values: np.ndarray) -> pa.Array:
    """(T, k) float32 rows as list<float32> (k may differ between episodes)."""
    t, k = values.shape
    offsets = pa.array(np.arange(t + 1, dtype=np.int32) * k, type=pa.int32())
    return pa.ListArray.from_arrays(offsets, pa.array(values.reshape(-1), type=pa.float32()))


def _write_parquet_atomic(path: Path, tables: Iterable[pa.Table], schema: pa.Schema) -> None:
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


def _place_file(src: Path, dst: Path) -> None:
    """``dst`` becomes the contents of ``src`` (hard link, else copy), atomically."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp:
        tmp.unlink(missing_ok=True)
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)


def _sandbox_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("slotdit-sandbox")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


# --------------------------------------------------------------------------------- the writer


class ShardWriter:
    """Stream episodes into one shard, ``root/staging/shard-{shard:05d}``.

    Frames go straight to the encoder and rows to the parquet writers, so memory holds one
    episode at a time. Everything is written under ``shard-XXXXX.tmp/``; :meth:`close` renames
    that folder to ``shard-XXXXX`` in one step, so a shard either exists complete or not at
    all. A stale ``.tmp`` of the same shard (a killed writer) is deleted on construction; an
    existing completed shard raises unless ``overwrite``. Usable as a context manager (an
    exception in the block aborts).
    """

    def __init__(self, root: str | os.PathLike, shard: int, fps: float,
                 camera_key: str = DEFAULT_CAMERA_KEY, codec: str = "libx264", crf: int = 18,
                 gop: int = 2, *, overwrite: bool = False) -> None:
        if int(shard) < 0:
            raise ValueError(f"shard must be >= 0, got {shard}")
        if int(gop) < 1:
            raise ValueError(f"gop must be >= 1, got {gop}")
        self.root = Path(root)
        self.shard = int(shard)
        self.fps = _fps_value(fps)
        self.camera_key = camera_key
        self.codec, self.crf, self.gop = codec, int(crf), int(gop)
        self.final_dir = staging_dir(root) / shard_name(shard)
        self.tmp_dir = staging_dir(root) / f"{shard_name(shard)}.tmp"
        if self.final_dir.exists() and not overwrite:
            raise FileExistsError(f"shard {self.final_dir} already exists (overwrite=True "
                                  "replaces it)")
        if self.tmp_dir.exists():
            shutil.rmtree(self.tmp_dir)
        self.tmp_dir.mkdir(parents=True)
        self._overwrite = overwrite
        self._container = None
        self._stream = None
        self._data_writer: pq.ParquetWriter | None = None
        self._extras_writer: pq.ParquetWriter | None = None
        self._episodes: list[dict[str, Any]] = []
        self._n_frames = 0
        self._n_packets = 0
        self._shape: tuple[int, int] | None = None
        self._dims: tuple[int, int] | None = None
        self._closed = False
        self._summary: dict[str, Any] | None = None

    # -- context manager
    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        elif not self._closed:
            self.close()

    @property
    def num_episodes(self) -> int:
        return len(self._episodes)

    @property
    def num_frames(self) -> int:
        return self._n_frames

    def _open_video(self, h: int, w: int) -> None:
        import av

        self._container = av.open(str(self.tmp_dir / "video.mp4"), mode="w", format="mp4")
        rate = _fps_fraction(self.fps)
        stream = self._container.add_stream(self.codec, rate=rate)
        stream.width, stream.height = w, h
        stream.pix_fmt = PIX_FMT
        stream.codec_context.gop_size = self.gop
        stream.codec_context.max_b_frames = 0
        stream.codec_context.time_base = 1 / rate
        options = {"g": str(self.gop), "bf": "0"}
        if self.codec in ("libx264", "libx265", "libsvtav1", "libaom-av1", "libvpx-vp9"):
            options["crf"] = str(self.crf)
        if self.codec in ("libx264", "libx265"):
            options["keyint_min"] = str(self.gop)
        stream.options = options
        self._stream = stream
        self._time_base = 1 / rate

    def _mux(self, packets) -> None:
        for packet in packets:
            self._container.mux(packet)
            if packet.size:
                self._n_packets += 1

    def add(self, ep: EpisodeRecord) -> None:
        """Append one episode: its frames to the video, its rows to the parquets."""
        import av

        if self._closed:
            raise RuntimeError(f"shard writer {self.final_dir.name} is closed")
        t = ep.length
        if t == 0:
            raise ValueError("an episode needs at least one frame")
        h, w = ep.frames.shape[1:3]
        if h % 2 or w % 2:
            raise ValueError(f"frames must have even height and width for {PIX_FMT}, got {h}x{w}")
        state = np.asarray(ep.state, dtype=np.float32)
        action = np.asarray(ep.action, dtype=np.float32)
        if state.ndim != 2 or action.ndim != 2:
            raise ValueError(f"state and action must be (T, n), got {state.shape} and "
                             f"{action.shape}")
        if self._shape is None:
            self._shape, self._dims = (h, w), (state.shape[1], action.shape[1])
            self._open_video(h, w)
        if (h, w) != self._shape:
            raise ValueError(f"frames are {h}x{w}, this shard's are {self._shape[0]}x"
                             f"{self._shape[1]}")
        if (state.shape[1], action.shape[1]) != self._dims:
            raise ValueError(f"state/action dims {state.shape[1]}/{action.shape[1]} differ "
                             f"from this shard's {self._dims[0]}/{self._dims[1]}")
        n_obj = len(ep.objects)
        if n_obj > 254:
            raise ValueError(f"{n_obj} objects do not fit uint8 mask labels")

        start = self._n_frames
        ep_local = len(self._episodes)
        # video
        for i in range(t):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(ep.frames[i]), format="rgb24")
            frame.pts = start + i
            frame.time_base = self._time_base
            self._mux(self._stream.encode(frame))
        # data rows
        frame_index = np.arange(t, dtype=np.int64)
        data = pa.table({
            "observation.state": _fixed_list(state),
            "action": _fixed_list(action),
            "timestamp": pa.array((frame_index / float(self.fps)).astype(np.float32)),
            "frame_index": pa.array(frame_index),
            "episode_index": pa.array(np.full(t, ep_local, dtype=np.int64)),
            "index": pa.array(start + frame_index),
            "task_index": pa.array(np.full(t, -1, dtype=np.int64)),
            "next.done": pa.array(np.asarray(ep.done, dtype=bool)),
            "primitive_index": pa.array(np.asarray(ep.primitive_index, dtype=np.int64)),
        })
        if self._data_writer is None:
            self._data_writer = pq.ParquetWriter(str(self.tmp_dir / "data.parquet"),
                                                 data.schema, compression="snappy")
        self._data_writer.write_table(data, row_group_size=t)
        # extras rows
        obj = np.asarray(ep.object_states, dtype=np.float32).reshape(t, n_obj * 4)
        extras = pa.table({
            "episode_index": pa.array(np.full(t, ep_local, dtype=np.int64)),
            "frame_index": pa.array(frame_index),
            "index": pa.array(start + frame_index),
            "mask": pa.array([_encode_mask(m) for m in ep.masks], type=pa.binary()),
            "object_states": _var_list(obj),
        })
        if self._extras_writer is None:
            self._extras_writer = pq.ParquetWriter(str(self.tmp_dir / "extras.parquet"),
                                                   extras.schema, compression="snappy")
        self._extras_writer.write_table(extras, row_group_size=t)
        # per-episode row
        self._episodes.append({
            "episode_index": ep_local,
            "seed": int(ep.seed),
            "instruction": str(ep.instruction),
            "length": t,
            "success": bool(ep.success),
            "objects": [str(o) for o in ep.objects],
            "object_info": _dumps(ep.object_info),
            "meta": _dumps(ep.meta),
            "from_frame": start,
            "from_timestamp": start / float(self.fps),
            "to_timestamp": (start + t) / float(self.fps),
            "video_stats": _stats_to_json(_image_stats(ep.frames)),
        })
        self._n_frames += t

    def close(self) -> dict[str, Any]:
        """Finish the files and rename the shard into place; returns its summary."""
        if self._closed:
            if self._summary is None:
                raise RuntimeError(f"shard writer {self.final_dir.name} was aborted")
            return self._summary
        try:
            if self._container is not None:
                self._mux(self._stream.encode(None))
                self._container.close()
            for writer in (self._data_writer, self._extras_writer):
                if writer is not None:
                    writer.close()
            if self._n_packets != self._n_frames:
                raise RuntimeError(f"encoder wrote {self._n_packets} packets for "
                                   f"{self._n_frames} frames")
            eps = pa.table({
                "episode_index": pa.array([e["episode_index"] for e in self._episodes],
                                          type=pa.int64()),
                "seed": pa.array([e["seed"] for e in self._episodes], type=pa.int64()),
                "instruction": pa.array([e["instruction"] for e in self._episodes],
                                        type=pa.string()),
                "length": pa.array([e["length"] for e in self._episodes], type=pa.int64()),
                "success": pa.array([e["success"] for e in self._episodes], type=pa.bool_()),
                "objects": pa.array([e["objects"] for e in self._episodes],
                                    type=pa.list_(pa.string())),
                "object_info": pa.array([e["object_info"] for e in self._episodes],
                                        type=pa.string()),
                "meta": pa.array([e["meta"] for e in self._episodes], type=pa.string()),
                "from_frame": pa.array([e["from_frame"] for e in self._episodes],
                                       type=pa.int64()),
                "from_timestamp": pa.array([e["from_timestamp"] for e in self._episodes],
                                           type=pa.float64()),
                "to_timestamp": pa.array([e["to_timestamp"] for e in self._episodes],
                                         type=pa.float64()),
                "video_stats": pa.array([_dumps(e["video_stats"]) for e in self._episodes],
                                        type=pa.string()),
            })
            pq.write_table(eps, str(self.tmp_dir / "episodes.parquet"), compression="snappy")
            summary = {
                "shard": self.shard,
                "episodes": len(self._episodes),
                "frames": self._n_frames,
                "successes": int(sum(e["success"] for e in self._episodes)),
                "fps": self.fps,
                "camera_key": self.camera_key,
                "height": self._shape[0] if self._shape else None,
                "width": self._shape[1] if self._shape else None,
                "state_dim": self._dims[0] if self._dims else None,
                "action_dim": self._dims[1] if self._dims else None,
                "codec": self.codec,
                "crf": self.crf,
                "gop": self.gop,
                "pix_fmt": PIX_FMT,
                "video_frames": self._n_packets,
                "gl_backend": os.environ.get("MUJOCO_GL"),
            }
            write_text_atomic(self.tmp_dir / "shard.json", json.dumps(summary, indent=2) + "\n")
            self._commit()
        except BaseException:
            self.abort()
            raise
        self._closed = True
        self._summary = {**summary, "path": str(self.final_dir)}
        return self._summary

    def _commit(self) -> None:
        if self.final_dir.exists():
            if not self._overwrite:
                raise FileExistsError(f"shard {self.final_dir} appeared while writing")
            old = self.final_dir.with_name(self.final_dir.name + ".old")
            if old.exists():
                shutil.rmtree(old)
            os.rename(self.final_dir, old)
            os.rename(self.tmp_dir, self.final_dir)
            shutil.rmtree(old)
        else:
            os.rename(self.tmp_dir, self.final_dir)

    def abort(self) -> None:
        """Drop everything this writer wrote (its ``.tmp`` folder)."""
        self._closed = True
        for closer in (getattr(self._container, "close", None),
                       getattr(self._data_writer, "close", None),
                       getattr(self._extras_writer, "close", None)):
            if closer is not None:
                try:
                    closer()
                except Exception:  # noqa: BLE001, S110 - dropping the files anyway
                    pass
        self._container = self._data_writer = self._extras_writer = None
        if self.tmp_dir.exists():
            shutil.rmtree(self.tmp_dir, ignore_errors=True)


# ------------------------------------------------------------------------------ finalisation


def _load_shard(root: Path, shard: int) -> tuple[Path, dict[str, Any], pa.Table]:
    folder = staging_dir(root) / shard_name(shard)
    if not (folder / "shard.json").is_file():
        if (folder.with_name(folder.name + ".tmp")).exists():
            raise FileNotFoundError(f"shard {shard} is incomplete ({folder.name}.tmp: its writer "
                                    "never closed); clean_staging() removes it")
        raise FileNotFoundError(f"shard {shard} not found: no {folder}/shard.json")
    summary = json.loads((folder / "shard.json").read_text())
    episodes = pq.read_table(folder / "episodes.parquet")
    return folder, summary, episodes


def _feature_names(n: int, prefix: str) -> list[str]:
    return [f"{prefix}_{i}" for i in range(n)]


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
    fps = _fps_value(fps)
    if max_episodes is not None and max_episodes < 0:
        raise ValueError(f"max_episodes must be >= 0, got {max_episodes}")
    if len(set(shards)) != len(shards):
        raise ValueError(f"shards repeat: {shards}")

    loaded = [(s, *_load_shard(root, s)) for s in shards]
    loaded = [item for item in loaded if item[2]["episodes"] > 0]
    if not loaded:
        raise ValueError("no episodes in the given shards")
    first = loaded[0][2]
    for s, _, summary, _ in loaded:
        if _fps_value(summary["fps"]) != fps:
            raise ValueError(f"shard {s} was written at {summary['fps']} fps, finalize got {fps}")
        for key in ("camera_key", "height", "width", "state_dim", "action_dim", "codec",
                    "crf", "gop"):
            if summary[key] != first[key]:
                raise ValueError(f"shard {s} has {key}={summary[key]!r}, shard "
                                 f"{loaded[0][0]} has {first[key]!r}")
    camera_key = first["camera_key"]
    h, w = first["height"], first["width"]
    state_dim, action_dim = first["state_dim"], first["action_dim"]

    # Which episodes of which shard go in, with their global numbering.
    plan = []  # (file k, shard id, folder, summary, kept episodes table)
    remaining = max_episodes
    for s, folder, summary, eps in loaded:
        if remaining is not None:
            if remaining == 0:
                break
            eps = eps.slice(0, min(remaining, eps.num_rows))
            remaining -= eps.num_rows
        plan.append((len(plan), s, folder, summary, eps))
    if sum(p[4].num_rows for p in plan) == 0:
        raise ValueError("max_episodes=0 leaves no episodes")

    tasks: dict[str, int] = {}
    for *_, eps in plan:
        for instruction in eps.column("instruction").to_pylist():
            tasks.setdefault(instruction, len(tasks))

    info_path = root / "meta" / "info.json"
    info_path.unlink(missing_ok=True)  # a folder with info.json is a finished dataset
    written: set[Path] = set()

    episode_rows: list[dict[str, Any]] = []
    extras_rows: list[dict[str, Any]] = []
    all_stats: dict[str, list[dict[str, np.ndarray]]] = {}
    ep_offset = 0
    frame_offset = 0
    for k, s, folder, summary, eps in plan:
        chunk, file = _chunk_file(k)
        n_eps = eps.num_rows
        lengths = eps.column("length").to_pylist()
        instructions = eps.column("instruction").to_pylist()
        task_ids = [tasks[t] for t in instructions]

        data_pf = pq.ParquetFile(folder / "data.parquet")
        extras_pf = pq.ParquetFile(folder / "extras.parquet")
        if data_pf.metadata.num_row_groups < n_eps or extras_pf.metadata.num_row_groups < n_eps:
            raise ValueError(f"shard {s}: fewer row groups than episodes")

        ep_stats: list[dict[str, dict[str, np.ndarray]]] = []
        offsets: list[int] = []
        data_path = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
        _write_parquet_atomic(data_path, _global_data_rows(
            data_pf, lengths, task_ids, ep_offset, frame_offset, ep_stats, offsets, s),
            data_pf.schema_arrow)
        written.add(data_path)
        extras_path = root / EXTRAS_PATH.format(chunk_index=chunk, file_index=file)
        _write_parquet_atomic(extras_path, _global_extras_rows(extras_pf, ep_offset, offsets),
                              extras_pf.schema_arrow)
        written.add(extras_path)

        video_path = root / VIDEO_PATH.format(video_key=camera_key, chunk_index=chunk,
                                              file_index=file)
        _place_file(folder / "video.mp4", video_path)
        written.add(video_path)

        cols = {name: eps.column(name).to_pylist() for name in eps.column_names}
        for i in range(n_eps):
            gi = ep_offset + i
            stats = ep_stats[i]
            video_stats = {key: np.asarray(v) for key, v in
                           json.loads(cols["video_stats"][i]).items()}
            stats = {camera_key: video_stats, **stats}
            for name, st in stats.items():
                all_stats.setdefault(name, []).append(st)
            row = {
                "episode_index": gi,
                "tasks": [instructions[i]],
                "length": lengths[i],
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": offsets[i],
                "dataset_to_index": offsets[i] + lengths[i],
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
            episode_rows.append(row)
            extras_rows.append({
                "episode_index": gi,
                "seed": cols["seed"][i],
                "instruction": instructions[i],
                "task_index": task_ids[i],
                "length": lengths[i],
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
                "source_shard": s,
                "source_episode": cols["episode_index"][i],
            })
        ep_offset += n_eps
        frame_offset += sum(lengths)

    total_episodes, total_frames = ep_offset, frame_offset

    # meta/episodes
    ep_table = _rows_to_table(episode_rows, {
        "episode_index": pa.int64(), "tasks": pa.list_(pa.string()), "length": pa.int64(),
        "data/chunk_index": pa.int64(), "data/file_index": pa.int64(),
        "dataset_from_index": pa.int64(), "dataset_to_index": pa.int64(),
        f"videos/{camera_key}/chunk_index": pa.int64(),
        f"videos/{camera_key}/file_index": pa.int64(),
        f"videos/{camera_key}/from_timestamp": pa.float64(),
        f"videos/{camera_key}/to_timestamp": pa.float64(),
        "meta/episodes/chunk_index": pa.int64(), "meta/episodes/file_index": pa.int64(),
    })
    episodes_path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    _write_parquet_atomic(episodes_path, [ep_table], ep_table.schema)
    written.add(episodes_path)

    # extras/episodes
    ex_table = _rows_to_table(extras_rows, {
        "episode_index": pa.int64(), "seed": pa.int64(), "instruction": pa.string(),
        "task_index": pa.int64(), "length": pa.int64(), "success": pa.bool_(),
        "objects": pa.list_(pa.string()), "object_info": pa.string(), "meta": pa.string(),
        "from_timestamp": pa.float64(), "to_timestamp": pa.float64(),
        "data/file_index": pa.int64(), "data/chunk_index": pa.int64(),
        "extras/chunk_index": pa.int64(), "extras/file_index": pa.int64(),
        "source_shard": pa.int64(), "source_episode": pa.int64(),
    })
    extras_episodes_path = root / EXTRAS_EPISODES_PATH
    _write_parquet_atomic(extras_episodes_path, [ex_table], ex_table.schema)
    written.add(extras_episodes_path)

    # meta/tasks.parquet: what pandas writes for DataFrame({"task_index"}, index=Index(name="task"))
    tasks_path = root / "meta" / "tasks.parquet"
    _write_tasks(tasks_path, list(tasks))

    # meta/stats.json
    stats = {name: _stats_to_json(_aggregate_stats(per_ep)) for name, per_ep in all_stats.items()}
    (root / "meta").mkdir(parents=True, exist_ok=True)
    write_text_atomic(root / "meta" / "stats.json", json.dumps(stats, indent=4) + "\n")

    _remove_stale(root, written)

    # meta/info.json, last
    names = names or {}
    video_info = _probe_video(plan[0][2] / "video.mp4")
    features: dict[str, Any] = {
        camera_key: {
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": h,
                "video.width": w,
                "video.codec": video_info.get("codec", first["codec"]),
                "video.pix_fmt": video_info.get("pix_fmt", first["pix_fmt"]),
                "video.fps": fps,
                "video.channels": 3,
                "video.g": first["gop"],
                "video.crf": first["crf"],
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
    gl = sorted({str(p[3].get("gl_backend")) for p in plan})
    sandbox_info = {
        "sandbox_version": _sandbox_version(),
        "gl_backend": gl[0] if len(gl) == 1 else gl,
        "image_size": [h, w],
        "camera_key": camera_key,
        "codec": first["codec"],
        "crf": first["crf"],
        "gop": first["gop"],
        "pix_fmt": first["pix_fmt"],
        "shards": [p[1] for p in plan],
        "extras": {
            "version": EXTRAS_VERSION,
            "episodes_path": EXTRAS_EPISODES_PATH,
            "frames_path": EXTRAS_PATH,
            "mask": "PNG-encoded (H, W) uint8 labels: 0 background, i+1 = objects[i], 255 = robot",
            "object_states": "list<float32> of n_objects*4: x, y, z, yaw per object",
        },
        **(extra_info or {}),
    }
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": total_episodes,
        "total_frames": total_frames,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{total_episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features,
        "sandbox": sandbox_info,
    }
    write_text_atomic(info_path, json.dumps(info, indent=4, default=_json_default) + "\n")

    if remove_staging:
        for _, s, folder, _, _ in plan:
            shutil.rmtree(folder)
    return {
        "root": str(root),
        "episodes": total_episodes,
        "frames": total_frames,
        "tasks": len(tasks),
        "files": len(plan),
        "shards": [p[1] for p in plan],
        "successes": int(sum(r["success"] for r in extras_rows)),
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
            stats[name] = _numeric_stats(col.flatten().to_numpy().reshape(t, col.type.list_size))
        for name in SCALAR_COLUMNS:
            stats[name] = _numeric_stats(table.column(name).to_numpy(zero_copy_only=False))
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

def _rows_to_table(rows: list[dict[str, Any]], types: dict[str, pa.DataType]) -> pa.Table:
    columns = {}
    for name in rows[0]:
        values = [r[name] for r in rows]
        columns[name] = pa.array(values, type=types.get(name))
    return pa.table(columns)


def _write_tasks(path: Path, tasks: list[str]) -> None:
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
    _write_parquet_atomic(path, [table], table.schema)


def _probe_video(path: Path) -> dict[str, Any]:
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {"codec": stream.codec_context.name, "pix_fmt": stream.codec_context.pix_fmt,
                "height": stream.codec_context.height, "width": stream.codec_context.width}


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
