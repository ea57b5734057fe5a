"""Stream episodes into one staged shard: video.mp4, data / extras / episodes parquet and
``shard.json`` (the files are described in :mod:`sandbox.dataset.format`)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Self

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sandbox.atomic import write_text_atomic
from sandbox.dataset.encoding import dumps, encode_mask, fixed_list, var_list
from sandbox.dataset.format import DEFAULT_CAMERA_KEY, PIX_FMT, fps_fraction, fps_value
from sandbox.dataset.record import EpisodeRecord
from sandbox.dataset.staging import shard_name, staging_dir
from sandbox.faults import fault_point
from sandbox.video import ENCODER_THREADS
from sandbox.dataset.stats import image_stats, stats_to_json

# episodes.parquet's columns, in order, with their types.
_EPISODE_COLUMNS = {
    "episode_index": pa.int64(),
    "seed": pa.int64(),
    "instruction": pa.string(),
    "length": pa.int64(),
    "success": pa.bool_(),
    "objects": pa.list_(pa.string()),
    "object_info": pa.string(),
    "meta": pa.string(),
    "from_frame": pa.int64(),
    "from_timestamp": pa.float64(),
    "to_timestamp": pa.float64(),
    "video_stats": pa.string(),
}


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
        self.fps = fps_value(fps)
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

    # -- writing
    def add(self, ep: EpisodeRecord) -> None:
        """Append one episode: its frames to the video, its rows to the parquets."""
        if self._closed:
            raise RuntimeError(f"shard writer {self.final_dir.name} is closed")
        state, action = self._check(ep)
        start, t = self._n_frames, ep.length
        ep_local = len(self._episodes)
        for i in range(t):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(ep.frames[i]), format="rgb24")
            frame.pts = start + i
            frame.time_base = self._time_base
            self._mux(self._stream.encode(frame))
        frame_index = np.arange(t, dtype=np.int64)
        self._data_writer = self._write_rows(
            self._data_writer, "data.parquet",
            self._data_table(ep, state, action, frame_index, start, ep_local))
        self._extras_writer = self._write_rows(
            self._extras_writer, "extras.parquet",
            self._extras_table(ep, frame_index, start, ep_local))
        self._episodes.append({
            "episode_index": ep_local,
            "seed": int(ep.seed),
            "instruction": str(ep.instruction),
            "length": t,
            "success": bool(ep.success),
            "objects": [str(o) for o in ep.objects],
            "object_info": dumps(ep.object_info),
            "meta": dumps(ep.meta),
            "from_frame": start,
            "from_timestamp": start / float(self.fps),
            "to_timestamp": (start + t) / float(self.fps),
            "video_stats": stats_to_json(image_stats(ep.frames)),
        })
        self._n_frames += t

    def _check(self, ep: EpisodeRecord) -> tuple[np.ndarray, np.ndarray]:
        """Validate an episode against this shard (the first one sets its frame size and
        state / action dims, and opens the video); returns its state and action as float32."""
        if ep.length == 0:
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
        if len(ep.objects) > 254:
            raise ValueError(f"{len(ep.objects)} objects do not fit uint8 mask labels")
        return state, action

    def _open_video(self, h: int, w: int) -> None:
        self._container = av.open(str(self.tmp_dir / "video.mp4"), mode="w", format="mp4")
        rate = fps_fraction(self.fps)
        stream = self._container.add_stream(self.codec, rate=rate)
        stream.width, stream.height = w, h
        stream.pix_fmt = PIX_FMT
        stream.codec_context.gop_size = self.gop
        stream.codec_context.max_b_frames = 0
        stream.codec_context.time_base = 1 / rate
        options = {"g": str(self.gop), "bf": "0", **ENCODER_THREADS}  # bytes from frames alone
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

    def _data_table(self, ep: EpisodeRecord, state: np.ndarray, action: np.ndarray,
                    frame_index: np.ndarray, start: int, ep_local: int) -> pa.Table:
        """The episode's LeRobot frame rows, shard-local indices, task_index -1."""
        t = len(frame_index)
        return pa.table({
            "observation.state": fixed_list(state),
            "action": fixed_list(action),
            "timestamp": pa.array((frame_index / float(self.fps)).astype(np.float32)),
            "frame_index": pa.array(frame_index),
            "episode_index": pa.array(np.full(t, ep_local, dtype=np.int64)),
            "index": pa.array(start + frame_index),
            "task_index": pa.array(np.full(t, -1, dtype=np.int64)),
            "next.done": pa.array(np.asarray(ep.done, dtype=bool)),
            "primitive_index": pa.array(np.asarray(ep.primitive_index, dtype=np.int64)),
        })

    @staticmethod
    def _extras_table(ep: EpisodeRecord, frame_index: np.ndarray, start: int,
                      ep_local: int) -> pa.Table:
        """The episode's per-frame masks (PNG) and object states, shard-local indices."""
        t, n_obj = len(frame_index), len(ep.objects)
        obj = np.asarray(ep.object_states, dtype=np.float32).reshape(t, n_obj * 4)
        return pa.table({
            "episode_index": pa.array(np.full(t, ep_local, dtype=np.int64)),
            "frame_index": pa.array(frame_index),
            "index": pa.array(start + frame_index),
            "mask": pa.array([encode_mask(m) for m in ep.masks], type=pa.binary()),
            "object_states": var_list(obj),
        })

    def _write_rows(self, writer: pq.ParquetWriter | None, name: str,
                    table: pa.Table) -> pq.ParquetWriter:
        """Append ``table`` as one row group of ``name`` (opened on the first episode)."""
        if writer is None:
            writer = pq.ParquetWriter(str(self.tmp_dir / name), table.schema,
                                      compression="snappy")
        writer.write_table(table, row_group_size=table.num_rows)
        return writer

    # -- finishing
    def close(self, extra_files: dict[str, str] | None = None) -> dict[str, Any]:
        """Finish the files, write ``extra_files`` (name: text, the caller's own records) next
        to them and rename the shard into place; returns its summary. The rename is the one
        step that commits the shard: before it, there is only the ``.tmp`` folder."""
        if self._closed:
            if self._summary is None:
                raise RuntimeError(f"shard writer {self.final_dir.name} was aborted")
            return self._summary
        try:
            if self._container is not None:
                self._mux(self._stream.encode(None))
                self._container.close()
            fault_point("shard-video")
            for writer in (self._data_writer, self._extras_writer):
                if writer is not None:
                    writer.close()
            fault_point("shard-frames")
            if self._n_packets != self._n_frames:
                raise RuntimeError(f"encoder wrote {self._n_packets} packets for "
                                   f"{self._n_frames} frames")
            pq.write_table(self._episodes_table(), str(self.tmp_dir / "episodes.parquet"),
                           compression="snappy")
            fault_point("shard-episodes")
            summary = self._shard_summary()
            write_text_atomic(self.tmp_dir / "shard.json", json.dumps(summary, indent=2) + "\n")
            fault_point("shard-summary")
            for name, text in (extra_files or {}).items():
                write_text_atomic(self.tmp_dir / name, text)
            fault_point("shard-recorded")  # the caller's records written too
            self._commit()
            fault_point("shard-renamed")
        except BaseException:
            self.abort()
            raise
        self._closed = True
        self._summary = {**summary, "path": str(self.final_dir)}
        return self._summary

    def _episodes_table(self) -> pa.Table:
        columns = {name: [e[name] for e in self._episodes] for name in _EPISODE_COLUMNS}
        columns["video_stats"] = [dumps(s) for s in columns["video_stats"]]
        return pa.table({name: pa.array(values, type=_EPISODE_COLUMNS[name])
                         for name, values in columns.items()})

    def _shard_summary(self) -> dict[str, Any]:
        """``shard.json``: counts, frame size, dims and video parameters, GL backend."""
        return {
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
