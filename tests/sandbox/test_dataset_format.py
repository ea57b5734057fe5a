"""The dataset writer/reader: LeRobot v3.0 layout, sandbox extras, atomicity, round trip."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sandbox.dataset.reader import DatasetError, SandboxDataset
from sandbox.dataset.record import EpisodeRecord
from sandbox.dataset.writer import (
    ShardWriter,
    clean_staging,
    completed_shards,
    decode_mask,
    finalize,
)

FPS = 10
H, W = 48, 64
KEY = "observation.images.front"
STATS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
LENGTHS = (20, 13, 27)


def make_episode(seed: int, length: int, n_objects: int, instruction: str) -> EpisodeRecord:
    """Coloured squares gliding over a smooth gradient; masks label the squares."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    colours = rng.integers(60, 240, (n_objects, 3))
    start = rng.uniform(12, 36, (n_objects, 2))
    velocity = rng.uniform(-0.8, 0.8, (n_objects, 2))
    frames = np.empty((length, H, W, 3), np.uint8)
    masks = np.zeros((length, H, W), np.uint8)
    object_states = np.zeros((length, n_objects, 4), np.float32)
    for t in range(length):
        img = np.stack([60 + 40 * np.sin(xx / 12 + t / 6), 80 + 30 * np.cos(yy / 9),
                        np.full_like(xx, 100.0)], axis=-1)
        for k in range(n_objects):
            cy, cx = start[k] + velocity[k] * t
            inside = (np.abs(yy - cy) < 6) & (np.abs(xx - cx) < 6)
            img[inside] = colours[k]
            masks[t][inside] = k + 1
            object_states[t, k] = (cx / W, cy / H, 0.02, 0.1 * t * (k + 1))
        frames[t] = np.clip(img, 0, 255).astype(np.uint8)
    done = np.zeros(length, bool)
    done[-1] = True
    return EpisodeRecord(
        seed=seed, instruction=instruction, frames=frames,
        state=rng.normal(size=(length, 3)).astype(np.float32),
        action=rng.uniform(-0.1, 0.1, (length, 2)).astype(np.float32),
        masks=masks, objects=[f"block_{k}" for k in range(n_objects)],
        object_states=object_states,
        object_info={f"block_{k}": {"colour": "red", "shape": "cube"} for k in range(n_objects)},
        done=done, primitive_index=np.arange(length, dtype=np.int64) // 3,
        success=seed % 2 == 0, meta={"task": "block2block", "steps": length, "attempt": 0})


@pytest.fixture(scope="module")
def episodes() -> list[EpisodeRecord]:
    return [make_episode(11, LENGTHS[0], 4, "push the red moon to the blue cube"),
            make_episode(12, LENGTHS[1], 2, "put the red blocks in a green bowl"),
            make_episode(13, LENGTHS[2], 3, "push the red moon to the blue cube")]


def write_shards(root: Path, episodes: list[EpisodeRecord]) -> None:
    """Episodes 0 and 1 into shard 3, episode 2 into shard 7."""
    with ShardWriter(root, 3, fps=FPS) as writer:
        writer.add(episodes[0])
        writer.add(episodes[1])
    with ShardWriter(root, 7, fps=FPS) as writer:
        writer.add(episodes[2])


def run_finalize(root: Path, **kwargs) -> dict:
    return finalize(root, [3, 7], fps=FPS, robot_type="xarm",
                    extra_info={"gl_backend": "egl", "note": "test"}, **kwargs)


@pytest.fixture(scope="module")
def root(tmp_path_factory, episodes) -> Path:
    root = tmp_path_factory.mktemp("dataset")
    write_shards(root, episodes)
    run_finalize(root)
    return root


@pytest.fixture(scope="module")
def ds(root):
    with SandboxDataset(root) as ds:
        yield ds


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and "staging" not in p.parts}


def episodes_table(root: Path) -> pa.Table:
    return pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")


# ---------------------------------------------------------------------------------- round trip


def test_round_trip(ds, episodes):
    assert ds.num_episodes == 3 and len(ds) == 3
    assert ds.num_frames == sum(LENGTHS)
    assert ds.fps == FPS and ds.camera_key == KEY
    assert ds.tasks == ["push the red moon to the blue cube", "put the red blocks in a green bowl"]
    for e, ep in enumerate(episodes):
        assert ds.length(e) == ep.length
        assert ds.instruction(e) == ep.instruction
        assert ds.seed(e) == ep.seed
        assert ds.success(e) == ep.success
        assert ds.objects(e) == ep.objects
        assert ds.object_info(e) == ep.object_info
        assert ds.meta(e) == ep.meta
        frames = ds.frames(e)
        assert frames.shape == ep.frames.shape and frames.dtype == np.uint8
        err = np.abs(frames.astype(np.int16) - ep.frames.astype(np.int16)).mean()
        assert err < 3, f"episode {e}: mean abs error {err:.2f} levels"
        table = ds.table(e)
        np.testing.assert_array_equal(table["state"], ep.state)
        np.testing.assert_array_equal(table["action"], ep.action)
        assert table["state"].dtype == np.float32 and table["action"].dtype == np.float32
        np.testing.assert_array_equal(table["next.done"], ep.done)
        np.testing.assert_array_equal(table["primitive_index"], ep.primitive_index)
        np.testing.assert_array_equal(table["frame_index"], np.arange(ep.length))
        np.testing.assert_array_equal(table["episode_index"], np.full(ep.length, e))
        np.testing.assert_array_equal(table["task_index"],
                                      np.full(ep.length, ds.tasks.index(ep.instruction)))
        masks = ds.masks(e)
        assert masks.dtype == np.uint8
        np.testing.assert_array_equal(masks, ep.masks)
        states = ds.object_states(e)
        assert states.dtype == np.float32
        np.testing.assert_array_equal(states, ep.object_states)


def test_random_access_frames_and_masks(ds, episodes):
    full = {e: ds.frames(e) for e in range(3)}
    picks = [(2, [26, 0, 13, 13, 5]), (0, [19]), (1, [0, 12]), (2, [1, 2, 3]), (0, [7, 3])]
    for e, idx in picks:  # interleaved episodes and files, backwards and forwards
        np.testing.assert_array_equal(ds.frames(e, idx), full[e][idx])
        np.testing.assert_array_equal(ds.masks(e, idx), episodes[e].masks[idx])
    small = ds.frames(2, [4, 9], size=(24, 32))
    assert small.shape == (2, 24, 32, 3)
    import cv2

    expected = cv2.resize(full[2][9], (32, 24), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(small[1], expected)
    assert ds.frames(1, []).shape == (0, H, W, 3)


def test_episodes_property(ds, episodes):
    rows = ds.episodes
    assert [r["episode_index"] for r in rows] == [0, 1, 2]
    for row, ep in zip(rows, episodes):
        assert row["seed"] == ep.seed and row["tasks"] == [ep.instruction]
        assert row["length"] == ep.length and row["objects"] == ep.objects
        assert row["object_info"] == ep.object_info and row["meta"] == ep.meta


# -------------------------------------------------------------------------- format conformance


def test_layout_files(root):
    files = sorted(str(p.relative_to(root)) for p in root.rglob("*")
                   if p.is_file() and "staging" not in p.parts)
    assert files == [
        "data/chunk-000/file-000.parquet",
        "data/chunk-000/file-001.parquet",
        "extras/chunk-000/file-000.parquet",
        "extras/chunk-000/file-001.parquet",
        "extras/episodes.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        f"videos/{KEY}/chunk-000/file-000.mp4",
        f"videos/{KEY}/chunk-000/file-001.mp4",
    ]


def test_info_json(root):
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == FPS and isinstance(info["fps"], int)
    assert info["robot_type"] == "xarm"
    assert info["total_episodes"] == 3
    assert info["total_frames"] == sum(LENGTHS)
    assert info["total_tasks"] == 2
    assert info["chunks_size"] == 1000
    assert info["data_files_size_in_mb"] == 100 and info["video_files_size_in_mb"] == 200
    assert info["splits"] == {"train": "0:3"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == \
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    features = info["features"]
    video = features[KEY]
    assert video["dtype"] == "video" and video["shape"] == [H, W, 3]
    assert video["names"] == ["height", "width", "channels"]
    assert video["info"] == {
        "video.height": H, "video.width": W, "video.codec": "h264", "video.pix_fmt": "yuv420p",
        "video.fps": FPS, "video.channels": 3, "video.g": 2, "video.crf": 18,
        "has_audio": False, "is_depth_map": False,
    }
    assert features["observation.state"]["dtype"] == "float32"
    assert features["observation.state"]["shape"] == [3]
    assert len(features["observation.state"]["names"]) == 3
    assert features["action"] == {"dtype": "float32", "shape": [2],
                                  "names": ["action_0", "action_1"]}
    for name, dtype in [("timestamp", "float32"), ("frame_index", "int64"),
                        ("episode_index", "int64"), ("index", "int64"), ("task_index", "int64"),
                        ("next.done", "bool"), ("primitive_index", "int64")]:
        assert features[name] == {"dtype": dtype, "shape": [1], "names": None}, name
    sandbox = info["sandbox"]
    assert sandbox["gl_backend"] == "egl" and sandbox["note"] == "test"
    assert sandbox["image_size"] == [H, W] and sandbox["codec"] == "libx264"
    assert sandbox["sandbox_version"] and sandbox["shards"] == [3, 7]


def test_data_parquet(root, episodes):
    info = json.loads((root / "meta/info.json").read_text())
    data_columns = {k for k, f in info["features"].items() if f["dtype"] != "video"}
    next_index, next_episode = 0, 0
    for k, n_eps in [(0, 2), (1, 1)]:
        path = root / f"data/chunk-000/file-{k:03d}.parquet"
        pf = pq.ParquetFile(path)
        schema = pf.schema_arrow
        assert set(schema.names) == data_columns  # lerobot casts to exactly its features
        assert schema.field("observation.state").type == pa.list_(pa.float32(), 3)
        assert schema.field("action").type == pa.list_(pa.float32(), 2)
        assert schema.field("timestamp").type == pa.float32()
        for name in ("frame_index", "episode_index", "index", "task_index", "primitive_index"):
            assert schema.field(name).type == pa.int64(), name
        assert schema.field("next.done").type == pa.bool_()
        assert pf.metadata.num_row_groups == n_eps  # one row group per episode
        for rg in range(n_eps):
            table = pf.read_row_group(rg)
            episode = table.column("episode_index").to_numpy()
            assert (episode == next_episode).all()
            assert table.num_rows == LENGTHS[next_episode]
            frame_index = table.column("frame_index").to_numpy()
            np.testing.assert_array_equal(frame_index, np.arange(table.num_rows))
            np.testing.assert_array_equal(table.column("timestamp").to_numpy(),
                                          (frame_index / FPS).astype(np.float32))
            np.testing.assert_array_equal(table.column("index").to_numpy(),
                                          np.arange(next_index, next_index + table.num_rows))
            next_index += table.num_rows
            next_episode += 1
    assert next_index == sum(LENGTHS) and next_episode == 3


def test_episodes_parquet(root, episodes):
    table = episodes_table(root)
    schema = table.schema
    for name in ("episode_index", "length", "data/chunk_index", "data/file_index",
                 "dataset_from_index", "dataset_to_index", f"videos/{KEY}/chunk_index",
                 f"videos/{KEY}/file_index", "meta/episodes/chunk_index",
                 "meta/episodes/file_index"):
        assert schema.field(name).type == pa.int64(), name
    assert schema.field("tasks").type == pa.list_(pa.string())
    assert schema.field(f"videos/{KEY}/from_timestamp").type == pa.float64()
    assert schema.field(f"videos/{KEY}/to_timestamp").type == pa.float64()
    info = json.loads((root / "meta/info.json").read_text())
    for feature in info["features"]:
        for stat in STATS:
            assert f"stats/{feature}/{stat}" in schema.names, (feature, stat)
    rows = table.to_pylist()
    assert [r["episode_index"] for r in rows] == [0, 1, 2]
    assert [r["tasks"] for r in rows] == [[ep.instruction] for ep in episodes]
    assert [r["length"] for r in rows] == list(LENGTHS)
    assert [r["data/file_index"] for r in rows] == [0, 0, 1]
    assert [r[f"videos/{KEY}/file_index"] for r in rows] == [0, 0, 1]
    assert all(r["data/chunk_index"] == 0 and r["meta/episodes/file_index"] == 0 for r in rows)
    to = 0
    for r in rows:  # contiguous global frame ranges
        assert r["dataset_from_index"] == to
        to = r["dataset_to_index"]
        assert to - r["dataset_from_index"] == r["length"]
    assert to == sum(LENGTHS)
    by_file: dict[int, float] = {}
    for r in rows:  # from/to timestamps cumulative within each video file
        f = r[f"videos/{KEY}/file_index"]
        start = r[f"videos/{KEY}/from_timestamp"]
        assert start == pytest.approx(by_file.get(f, 0.0), abs=1e-9)
        end = r[f"videos/{KEY}/to_timestamp"]
        assert end == pytest.approx(start + r["length"] / FPS, abs=1e-9)
        by_file[f] = end
    # per-episode stats: exact for the vectors, lerobot's shapes for the camera
    ep1 = episodes[1]
    np.testing.assert_allclose(rows[1]["stats/action/min"], ep1.action.min(axis=0))
    np.testing.assert_allclose(rows[1]["stats/action/mean"], ep1.action.mean(axis=0), rtol=1e-6)
    assert rows[1]["stats/action/count"] == [ep1.length]
    assert rows[1]["stats/index/min"] == [LENGTHS[0]]
    assert np.asarray(rows[1][f"stats/{KEY}/mean"]).shape == (3, 1, 1)


def test_video_files(root):
    import av

    rows = episodes_table(root).to_pylist()
    for k in (0, 1):
        referenced = sum(r["length"] for r in rows if r[f"videos/{KEY}/file_index"] == k)
        with av.open(str(root / f"videos/{KEY}/chunk-000/file-{k:03d}.mp4")) as container:
            stream = container.streams.video[0]
            assert stream.codec_context.name == "h264"
            assert stream.codec_context.pix_fmt == "yuv420p"
            assert (stream.codec_context.height, stream.codec_context.width) == (H, W)
            assert stream.average_rate == FPS
            packets = [p for p in container.demux(stream) if p.size]
            assert len(packets) == referenced
            packets.sort(key=lambda p: p.pts)
            tb = stream.time_base
            times = [float(p.pts * tb) for p in packets]
            np.testing.assert_allclose(times, np.arange(referenced) / FPS, atol=1e-9)  # CFR
            keyframes = [i for i, p in enumerate(packets) if p.is_keyframe]
            assert keyframes[:] == list(range(0, referenced, 2))  # g=2
            container.seek(0)
            assert sum(1 for _ in container.decode(stream)) == referenced


def test_tasks_parquet(root):
    table = pq.read_table(root / "meta/tasks.parquet")
    assert table.schema.field("task_index").type == pa.int64()
    assert table.column("task").to_pylist() == ["push the red moon to the blue cube",
                                                "put the red blocks in a green bowl"]
    assert table.column("task_index").to_pylist() == [0, 1]
    pandas_meta = json.loads(table.schema.metadata[b"pandas"])
    assert pandas_meta["index_columns"] == ["task"]
    try:
        import pandas as pd
    except ImportError:
        return
    df = pd.read_parquet(root / "meta/tasks.parquet")
    assert list(df.index) == table.column("task").to_pylist()
    assert df.loc["put the red blocks in a green bowl"].task_index == 1


def test_stats_json(root, episodes):
    stats = json.loads((root / "meta/stats.json").read_text())
    info = json.loads((root / "meta/info.json").read_text())
    assert set(stats) == set(info["features"])
    for feature, st in stats.items():
        assert set(st) == set(STATS), feature
    actions = np.concatenate([ep.action for ep in episodes]).astype(np.float64)
    np.testing.assert_allclose(stats["action"]["mean"], actions.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(stats["action"]["std"], actions.std(axis=0), rtol=1e-6)
    np.testing.assert_allclose(stats["action"]["min"], actions.min(axis=0))
    np.testing.assert_allclose(stats["action"]["max"], actions.max(axis=0))
    assert stats["action"]["count"] == [sum(LENGTHS)]
    assert stats["index"]["min"] == [0] and stats["index"]["max"] == [sum(LENGTHS) - 1]
    assert np.asarray(stats[KEY]["mean"]).shape == (3, 1, 1)
    assert 0 <= np.min(stats[KEY]["min"]) <= np.max(stats[KEY]["max"]) <= 1


def test_extras_files(root, episodes):
    ex = pq.read_table(root / "extras/episodes.parquet")
    assert ex.column("episode_index").to_pylist() == [0, 1, 2]
    assert ex.schema.field("objects").type == pa.list_(pa.string())
    assert ex.column("seed").to_pylist() == [ep.seed for ep in episodes]
    assert [json.loads(m) for m in ex.column("meta").to_pylist()] == [ep.meta for ep in episodes]
    assert ex.column("source_shard").to_pylist() == [3, 3, 7]
    assert ex.column("source_episode").to_pylist() == [0, 1, 0]
    pf = pq.ParquetFile(root / "extras/chunk-000/file-000.parquet")
    assert pf.metadata.num_row_groups == 2
    rg = pf.read_row_group(1)
    assert rg.column("episode_index").to_pylist() == [1] * LENGTHS[1]
    assert rg.column("index").to_pylist() == list(range(LENGTHS[0], LENGTHS[0] + LENGTHS[1]))
    assert rg.schema.field("mask").type == pa.binary()
    np.testing.assert_array_equal(decode_mask(rg.column("mask")[4].as_py()), episodes[1].masks[4])


# ---------------------------------------------------------------------------------- atomicity


KILLED_WRITER = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    from sandbox.dataset.record import EpisodeRecord
    from sandbox.dataset.writer import ShardWriter
    T = 6
    ep = EpisodeRecord(seed=1, instruction="x", frames=np.zeros((T, 16, 16, 3), np.uint8),
                       state=np.zeros((T, 2), np.float32), action=np.zeros((T, 2), np.float32),
                       masks=np.zeros((T, 16, 16), np.uint8), objects=[],
                       object_states=np.zeros((T, 0, 4), np.float32), object_info={},
                       done=np.arange(T) == T - 1, primitive_index=np.arange(T), success=True)
    writer = ShardWriter(sys.argv[1], 0, fps=10)
    writer.add(ep)
    writer.add(ep)
    os.kill(os.getpid(), signal.SIGKILL)
""")


def test_killed_writer_leaves_no_shard(tmp_path):
    proc = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(tmp_path)],
                          check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    assert sorted(p.name for p in (tmp_path / "staging").iterdir()) == ["shard-00000.tmp"]
    assert completed_shards(tmp_path) == []
    with pytest.raises(FileNotFoundError, match="incomplete"):
        finalize(tmp_path, [0], fps=10, robot_type="x")
    removed = clean_staging(tmp_path)
    assert [p.name for p in removed] == ["shard-00000.tmp"]
    assert list((tmp_path / "staging").iterdir()) == []


def test_abort_and_exception_leave_nothing(tmp_path, episodes):
    writer = ShardWriter(tmp_path, 1, fps=FPS)
    writer.add(episodes[1])
    writer.abort()
    assert list((tmp_path / "staging").iterdir()) == []
    with pytest.raises(RuntimeError, match="boom"), ShardWriter(tmp_path, 2, fps=FPS) as writer:
        writer.add(episodes[1])
        raise RuntimeError("boom")
    assert list((tmp_path / "staging").iterdir()) == []


def test_close_summary_and_existing_shard(tmp_path, episodes):
    writer = ShardWriter(tmp_path, 5, fps=FPS)
    writer.add(episodes[1])
    summary = writer.close()
    assert summary["episodes"] == 1 and summary["frames"] == LENGTHS[1]
    assert summary["video_frames"] == LENGTHS[1]
    assert Path(summary["path"]) == tmp_path / "staging" / "shard-00005"
    assert sorted(p.name for p in (tmp_path / "staging/shard-00005").iterdir()) == [
        "data.parquet", "episodes.parquet", "extras.parquet", "shard.json", "video.mp4"]
    assert completed_shards(tmp_path) == [5]
    with pytest.raises(FileExistsError):
        ShardWriter(tmp_path, 5, fps=FPS)
    replacement = ShardWriter(tmp_path, 5, fps=FPS, overwrite=True)
    replacement.add(episodes[0])
    assert replacement.close()["frames"] == LENGTHS[0]
    assert completed_shards(tmp_path) == [5]


def test_writer_rejects_bad_episodes(tmp_path, episodes):
    writer = ShardWriter(tmp_path, 0, fps=FPS)
    writer.add(episodes[0])
    odd = make_episode(5, 4, 1, "x")
    odd.frames = np.zeros((4, H, W - 1, 3), np.uint8)
    with pytest.raises(ValueError, match="even"):
        writer.add(odd)
    other = make_episode(5, 4, 1, "x")
    other.action = np.zeros((4, 7), np.float32)
    with pytest.raises(ValueError, match="dims"):
        writer.add(other)
    writer.abort()


def test_finalize_twice_is_byte_identical(tmp_path, episodes):
    write_shards(tmp_path, episodes)
    run_finalize(tmp_path)
    first = tree_digest(tmp_path)
    run_finalize(tmp_path)
    assert tree_digest(tmp_path) == first
    # a smaller run in between leaves no stale files behind, and the full one comes back
    finalize(tmp_path, [7], fps=FPS, robot_type="xarm")
    assert not (tmp_path / "data/chunk-000/file-001.parquet").exists()
    assert SandboxDataset(tmp_path).num_episodes == 1
    run_finalize(tmp_path)
    assert tree_digest(tmp_path) == first


def test_remove_staging_keeps_a_readable_dataset(tmp_path, episodes):
    write_shards(tmp_path, episodes)
    summary = run_finalize(tmp_path, remove_staging=True)
    assert summary["episodes"] == 3 and summary["frames"] == sum(LENGTHS)
    assert completed_shards(tmp_path) == []
    ds = SandboxDataset(tmp_path)
    assert np.abs(ds.frames(2).astype(int) - episodes[2].frames).mean() < 3
    with pytest.raises(FileNotFoundError, match="shard 3 not found"):
        run_finalize(tmp_path)


# ------------------------------------------------------------------------------- max_episodes


def test_max_episodes_truncates_last_shard(tmp_path, episodes):
    write_shards(tmp_path, episodes)
    run_finalize(tmp_path, max_episodes=1)
    info = json.loads((tmp_path / "meta/info.json").read_text())
    assert info["total_episodes"] == 1 and info["total_frames"] == LENGTHS[0]
    assert info["splits"] == {"train": "0:1"} and info["total_tasks"] == 1
    assert not (tmp_path / "data/chunk-000/file-001.parquet").exists()
    pf = pq.ParquetFile(tmp_path / "data/chunk-000/file-000.parquet")
    assert pf.metadata.num_rows == LENGTHS[0] and pf.metadata.num_row_groups == 1
    assert pq.read_table(tmp_path / "extras/episodes.parquet").num_rows == 1
    assert pq.ParquetFile(tmp_path / "extras/chunk-000/file-000.parquet").metadata.num_rows \
        == LENGTHS[0]
    ds = SandboxDataset(tmp_path)
    assert ds.num_episodes == 1 and ds.tasks == [episodes[0].instruction]
    np.testing.assert_array_equal(ds.masks(0), episodes[0].masks)
    assert np.abs(ds.frames(0).astype(int) - episodes[0].frames).mean() < 3
    with pytest.raises(IndexError):
        ds.length(1)

    run_finalize(tmp_path, max_episodes=2)  # exactly shard 3: shard 7 is left out
    ds = SandboxDataset(tmp_path)
    assert ds.num_episodes == 2 and ds.num_frames == LENGTHS[0] + LENGTHS[1]
    assert not (tmp_path / f"videos/{KEY}/chunk-000/file-001.mp4").exists()


# --------------------------------------------------------------------------------- reader errors


def test_reader_errors(tmp_path, root, ds):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        SandboxDataset(tmp_path / "nope")
    with pytest.raises(DatasetError, match="meta/info.json"):
        SandboxDataset(tmp_path)
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta/info.json").write_text(json.dumps({"codebase_version": "v2.1"}))
    with pytest.raises(DatasetError, match="v2.1"):
        SandboxDataset(tmp_path)
    with pytest.raises(IndexError, match="episode 3 out of range.*3 episodes"):
        ds.frames(3)
    with pytest.raises(IndexError, match="out of range"):
        ds.instruction(-1)
    with pytest.raises(IndexError, match="frame index 13 out of range for episode 1"):
        ds.frames(1, [0, 13])
    with pytest.raises(TypeError):
        ds.length("0")


# ------------------------------------------------------------------------------ lerobot reader


def test_lerobot_reads_it(root, ds, episodes):
    pytest.importorskip("lerobot")
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ModuleNotFoundError as exc:
        if not (exc.name or "").startswith("lerobot"):
            pytest.skip(f"lerobot's dataset reader needs {exc.name}")
        from lerobot.common.datasets.lerobot_dataset import LeRobotDataset  # lerobot < 0.4
    copy = root.parent / "lerobot_copy"
    if not copy.exists():  # lerobot may write caches next to the data
        shutil.copytree(root, copy, ignore=shutil.ignore_patterns("staging"))
    dataset = LeRobotDataset("sandbox/test", root=copy)
    assert dataset.num_episodes == 3
    assert len(dataset) == sum(LENGTHS)
    assert dataset.fps == FPS
    assert dataset.meta.video_keys == [KEY]
    assert dataset.meta.total_tasks == 2
    offsets = np.cumsum((0,) + LENGTHS)
    samples = [(0, 0), (1, 5), (1, LENGTHS[1] - 1), (2, LENGTHS[2] - 1)]
    for e, t in samples:  # the parquet side, without decoding video
        row = dataset.hf_dataset[int(offsets[e] + t)]
        assert int(row["episode_index"]) == e and int(row["frame_index"]) == t
        assert int(row["index"]) == offsets[e] + t
        np.testing.assert_allclose(np.asarray(row["action"]), episodes[e].action[t])
        np.testing.assert_allclose(np.asarray(row["observation.state"]), episodes[e].state[t])
        assert dataset.meta.tasks.iloc[int(row["task_index"])].name == episodes[e].instruction
    try:
        item = dataset[0]
    except (ImportError, OSError) as exc:  # torchcodec without its FFmpeg libraries, ...
        pytest.skip(f"lerobot cannot decode video here: {exc}")
    except AttributeError as exc:  # torchvision >= 0.24 dropped io.VideoReader
        if "VideoReader" not in str(exc):
            raise
        pytest.skip(f"lerobot cannot decode video here: {exc}")
    for e, t in samples:
        item = dataset[int(offsets[e] + t)]
        assert int(item["episode_index"]) == e and int(item["frame_index"]) == t
        np.testing.assert_allclose(np.asarray(item["action"]), episodes[e].action[t])
        assert item["task"] == episodes[e].instruction
        image = np.asarray(item[KEY])  # (3, H, W) float in 0..1
        assert image.shape == (3, H, W)
        pixels = np.round(image.transpose(1, 2, 0) * 255).astype(np.uint8)
        np.testing.assert_array_equal(pixels, ds.frames(e, [t])[0])  # the same decoded frame
