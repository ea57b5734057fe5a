"""Dataset generation on real rollouts: resume after a kill, determinism, CLI, loader, inspect."""

import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from sandbox.dataset.generator import GenerateConfig, generate
from sandbox.dataset.reader import SandboxDataset
from sandbox.registry import UnknownNameError, get_task

TASK = "lt-block4-b2b"


ROOT = Path(__file__).resolve().parents[2]


def _cli(*args, cwd):
    # PYTHONPATH: the subprocess imports this checkout's code, whatever its cwd
    return subprocess.Popen([sys.executable, "-m", "sandbox", *args], cwd=cwd,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _args(out, episodes=5, *extra):
    return ["generate", "--task", TASK, "--episodes", str(episodes), "--out", str(out),
            "--image-size", "64", "--shard-attempts", "2", "--no-progress", *extra]


def _episodes(root):
    data = SandboxDataset(root)
    return data, [(data.seed(e), data.instruction(e), data.table(e)["action"].tolist())
                  for e in range(data.num_episodes)]


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen") / "clean"
    proc = _cli(*_args(root), cwd=root.parent)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    return root


def test_generated_dataset_has_the_requested_successful_episodes(clean_run):
    data, eps = _episodes(clean_run)
    assert data.num_episodes == 5
    assert all(data.success(e) for e in range(5))
    for e in range(5):
        n = data.length(e)
        assert data.frames(e).shape == (n, 64, 64, 3)
        assert data.masks(e).shape == (n, 64, 64) and data.masks(e).max() >= 1
        assert data.object_states(e).shape == (n, 4, 4)
        table = data.table(e)
        assert table["next.done"][-1] and not table["next.done"][:-1].any()
        np.testing.assert_array_equal(table["action"][-1], 0.0)
    assert len({s for s, _, _ in eps}) == 5  # distinct seeds


def test_kill_mid_episode_then_resume_gives_the_same_dataset(clean_run, tmp_path):
    root = tmp_path / "resumed"
    proc = _cli(*_args(root), cwd=tmp_path)
    staging = root / "staging"
    deadline = time.time() + 300
    # Wait until one shard is done and the next is being written, then kill hard.
    while time.time() < deadline:
        if (staging / "shard-00000").is_dir() and list(staging.glob("*.tmp")):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (root / "meta" / "info.json").exists()
    assert list(staging.glob("*.tmp"))  # killed inside a shard, mid-episode
    again = _cli(*_args(root), cwd=tmp_path)
    out, err = again.communicate(timeout=600)
    assert again.returncode == 0, err[-2000:]
    assert not list(staging.glob("*.tmp"))
    clean, clean_eps = _episodes(clean_run)
    resumed, resumed_eps = _episodes(root)
    assert resumed_eps == clean_eps  # same seeds, instructions, actions: nothing lost or doubled
    for e in range(clean.num_episodes):
        np.testing.assert_array_equal(resumed.masks(e), clean.masks(e))
        np.testing.assert_array_equal(resumed.object_states(e), clean.object_states(e))
        # the same bytes: the encoder's output depends on its frames alone (one thread)
        np.testing.assert_array_equal(resumed.frames(e), clean.frames(e))


def test_more_workers_same_dataset(clean_run, tmp_path):
    root = tmp_path / "two"
    proc = _cli(*_args(root, 5, "--workers", "2"), cwd=tmp_path)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    assert _episodes(root)[1] == _episodes(clean_run)[1]


def test_other_settings_into_the_same_folder_are_refused(clean_run):
    proc = _cli(*_args(clean_run, 5, "--seed", "7"), cwd=clean_run.parent)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "other settings" in err


def test_an_oracle_option_is_recorded_and_checked_before_any_shard(tmp_path):
    root = tmp_path / "original"
    proc = _cli(*_args(root, 2, "--oracle-option", "speed=original"), cwd=tmp_path)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    info = json.loads((root / "meta" / "info.json").read_text())["sandbox"]["sandbox"]
    assert info["oracle_options"] == {"speed": "original"}
    actions = np.concatenate([SandboxDataset(root).table(e)["action"] for e in range(2)])
    assert np.linalg.norm(np.stack(actions), axis=1).max() <= 0.03 + 1e-6
    proc = _cli(*_args(root, 2), cwd=tmp_path)          # the default speed into that folder
    assert proc.wait(timeout=120) == 2 and "other settings" in proc.stderr.read()
    proc = _cli(*_args(tmp_path / "bad", 2, "--oracle-option", "speed=turbo"), cwd=tmp_path)
    assert proc.wait(timeout=120) == 2 and "one of fast, original, slow" in proc.stderr.read()
    assert not (tmp_path / "bad").exists()


def test_cliport_generation_records_the_primitive_frames(tmp_path):
    info = generate(GenerateConfig(task="cliport-seen", out=tmp_path / "cp", episodes=2,
                                   image_size=(48, 48), shard_attempts=2, progress=False))
    data = SandboxDataset(tmp_path / "cp")
    assert info["total_episodes"] == 2
    for e in range(2):
        n = data.length(e)
        assert n > 20  # frames from inside the pick-and-place
        table = data.table(e)
        assert table["action"].shape == (n, 6)
        steps = data.meta(e)["steps"]
        assert table["primitive_index"].max() == steps


def test_loader_clips(clean_run):
    import torch

    from sandbox.dataset.loader import ClipDataset, clip_loader, collate_clips

    ds = ClipDataset(clean_run, clip_length=4, size=(32, 32), with_masks=True,
                     with_object_states=True)
    item = ds[0]
    assert item["frames"].shape == (4, 3, 32, 32) and item["frames"].dtype == torch.uint8
    assert item["masks"].shape == (4, 32, 32) and item["object_states"].shape == (4, 4, 4)
    assert item["action"].shape == (4, 2) and isinstance(item["instruction"], str)
    rnd = ClipDataset(clean_run, clip_length=4, sampling="random", clips_per_epoch=6, seed=3)
    a = [rnd.window(i) for i in range(6)]
    assert a == [rnd.window(i) for i in range(6)]
    rnd.set_epoch(1)
    assert a != [rnd.window(i) for i in range(6)]
    batch = collate_clips([ds[i] for i in range(2)])
    assert batch["frames"].shape == (2, 4, 3, 32, 32) and len(batch["instruction"]) == 2
    loader = clip_loader(ds, batch_size=2, num_workers=2)
    assert sum(b["frames"].shape[0] for b in loader) == len(ds)


def test_inspect_info_and_show(clean_run, tmp_path):
    from sandbox.dataset import inspect

    text = inspect.info_text(clean_run)
    assert "episodes 5" in text and "top instructions" in text
    video, png = inspect.show(clean_run, 2, tmp_path)
    assert video.exists() and png.exists()
    with pytest.raises(IndexError):
        inspect.show(clean_run, 99, tmp_path)
    proc = _cli("dataset", "info", str(clean_run), cwd=tmp_path)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0 and "episodes 5" in out


def test_framing_is_recorded_and_a_legacy_dataset_resumes_only_as_crop(tmp_path):
    """``generate.json`` and ``info.json`` say how frames were framed; a dataset written before
    framing was recorded was framed ``crop``, so it continues with ``crop`` and refuses
    ``squash``."""
    root = tmp_path / "legacy"
    cfg = dict(task=TASK, out=root, split="val", image_size=(64, 64), shard_attempts=1,
               progress=False)
    generate(GenerateConfig(episodes=1, framing="crop", **cfg))
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["sandbox"]["sandbox"]["framing"] == "crop"
    settings = json.loads((root / "generate.json").read_text())
    assert settings.pop("framing") == "crop"
    (root / "generate.json").write_text(json.dumps(settings))  # as written before
    generate(GenerateConfig(episodes=2, framing="crop", **cfg))
    assert SandboxDataset(root).num_episodes == 2 and SandboxDataset(root).framing == "crop"
    with pytest.raises(ValueError, match="other settings"):
        generate(GenerateConfig(episodes=3, framing="squash", **cfg))
    with pytest.raises(ValueError, match="valid: squash, crop"):
        GenerateConfig(episodes=1, framing="wide", **cfg)


def test_datasets_made_one_after_another_in_one_process_keep_their_own_settings(tmp_path):
    """The in-process env cache is keyed by frame size and framing: a second dataset with other
    settings is rendered with them, not with the first one's renderer."""
    frames = {}
    for size, framing in (((64, 64), "crop"), ((96, 96), "crop"), ((96, 96), "squash")):
        root = tmp_path / f"{size[0]}-{framing}"
        generate(GenerateConfig(task=TASK, out=root, episodes=1, split="val", image_size=size,
                                framing=framing, shard_attempts=1, progress=False))
        frames[size, framing] = SandboxDataset(root).frames(0, [0])[0]
    assert frames[(64, 64), "crop"].shape[:2] == (64, 64)
    assert frames[(96, 96), "crop"].shape[:2] == (96, 96)
    diff = np.abs(frames[(96, 96), "crop"].astype(int) - frames[(96, 96), "squash"]).mean()
    assert diff > 5, diff   # the same scene, framed otherwise


def test_a_random_prefix_starts_episodes_where_the_oracle_never_goes(tmp_path):
    """With ``--prefix-agent random`` each episode begins after 1..N unrecorded random steps
    from the episode seed's reset: its first frame is another scene, the oracle
    still finishes it, and the dataset says how it was made."""
    root = tmp_path / "prefix"
    proc = _cli(*_args(root, 2, "--prefix-agent", "random", "--prefix-steps", "8"),
                cwd=tmp_path)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    data = SandboxDataset(root)
    assert data.num_episodes == 2 and all(data.success(e) for e in range(2))
    env = get_task(TASK).make_env(image_size=None)
    info = json.loads((root / "meta" / "info.json").read_text())["sandbox"]["sandbox"]
    assert (info["prefix_agent"], info["prefix_steps"]) == ("random", 8)
    for e in range(2):
        assert 1 <= data.meta(e)["prefix_steps"] <= 8
        first = data.table(e)["state"][0]
        reset = env.reset(seed=data.seed(e))[0]["effector_translation"]
        assert np.abs(first - reset).max() > 1e-3, (first, reset)   # the effector has moved
    with pytest.raises(ValueError, match="both an agent and a positive step count"):
        GenerateConfig(task=TASK, out=tmp_path / "x", episodes=1, prefix_agent="random")
    with pytest.raises(UnknownNameError, match="valid agents: .*random"):
        generate(GenerateConfig(task=TASK, out=tmp_path / "y", episodes=1, prefix_agent="nobody",
                                prefix_steps=2, progress=False))
    assert not (tmp_path / "y").exists()


def test_a_prefix_agent_gets_its_options_and_a_bad_one_is_refused_before_any_shard(tmp_path):
    """``--prefix-option`` reaches the prefix agent (here the state agent's DDIM steps) and is
    recorded with the dataset; an option the agent does not take stops the run up front."""
    cfg = dict(task=TASK, episodes=1, image_size=(32, 32), shard_attempts=1, progress=False,
               prefix_agent="slotdit-state", prefix_steps=3)
    generate(GenerateConfig(out=tmp_path / "d", prefix_options=(("sampling_steps", "2"),), **cfg))
    info = json.loads((tmp_path / "d" / "meta" / "info.json").read_text())["sandbox"]["sandbox"]
    assert info["prefix_agent"] == "slotdit-state"
    assert info["prefix_options"] == {"sampling_steps": "2"}
    assert SandboxDataset(tmp_path / "d").num_episodes == 1
    proc = _cli("generate", "--task", TASK, "--episodes", "1", "--out", str(tmp_path / "bad"),
                "--image-size", "32", "--prefix-agent", "slotdit-state", "--prefix-steps", "3",
                "--prefix-option", "sampling_step=2", cwd=tmp_path)
    assert proc.wait(timeout=120) == 2
    assert "unknown agent options ['sampling_step']; valid: " in proc.stderr.read()
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ValueError, match="need a prefix agent"):
        GenerateConfig(task=TASK, out=tmp_path / "x", episodes=1,
                       prefix_options=(("sampling_steps", "2"),))


def test_an_image_agent_as_prefix_sees_its_own_frames_while_the_dataset_keeps_its_size(tmp_path):
    """On-policy recovery data: the shipped ``slotdit`` agent acts first on the 224x224 frames
    it was trained on; the oracle's episode from there is recorded at the dataset's size."""
    cfg = dict(task=TASK, episodes=1, image_size=(64, 64), shard_attempts=1, progress=False,
               prefix_agent="slotdit", prefix_steps=3)
    generate(GenerateConfig(out=tmp_path / "d", **cfg))
    data = SandboxDataset(tmp_path / "d")
    assert data.num_episodes == 1 and data.frames(0, [0]).shape == (1, 64, 64, 3)
    assert 1 <= data.meta(0)["prefix_steps"] <= 3
    with pytest.raises(ValueError, match="framed 'squash'; generate with --framing squash"):
        generate(GenerateConfig(out=tmp_path / "c", framing="crop", **cfg))


def _file_hashes(root):
    """sha256 of every dataset file (the staged shards left aside), by relative path."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))
            if p.is_file() and "staging" not in p.relative_to(root).parts}


def test_a_small_job_is_cut_into_shards_for_the_workers_and_their_count_changes_no_byte(
        tmp_path):
    """Without --shard-attempts a 3-episode job makes several shards (the old default put all
    of it in one 25-attempt shard: one worker busy whatever --workers said); the shard size
    follows from the episode count alone, so one worker and two write the same bytes."""
    hashes = {}
    for workers in (1, 2):
        root = tmp_path / f"w{workers}"
        proc = _cli("generate", "--task", TASK, "--episodes", "3", "--out", str(root),
                    "--image-size", "32", "--no-progress", "--workers", str(workers),
                    cwd=tmp_path)
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-2000:]
        hashes[workers] = _file_hashes(root)
        info = json.loads((root / "meta" / "info.json").read_text())
        assert info["total_episodes"] == 3
        assert len(info["sandbox"]["shards"]) >= 2, info["sandbox"]["shards"]
    assert hashes[1] == hashes[2]


def test_the_bar_advances_per_episode_and_the_last_line_counts_the_dataset(tmp_path):
    """With a shard larger than the job (5 attempts for 3 episodes) the bar still moves one
    episode at a time, and the closing line counts the dataset's episodes and the attempts
    they took, not the shard's kept episodes."""
    root = tmp_path / "bar"
    proc = _cli("generate", "--task", TASK, "--episodes", "3", "--out", str(root),
                "--image-size", "32", "--shard-attempts", "5", cwd=tmp_path)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    counts = [int(n) for n in re.findall(r"\| (\d)/3 \[", err)]
    assert {1, 2, 3} <= set(counts), err[-2000:]
    assert all(b - a in (0, 1) for a, b in pairwise(counts)), counts
    data = SandboxDataset(root)
    attempts = data.meta(data.num_episodes - 1)["attempt"] + 1
    line = out.strip().splitlines()[-1]
    assert line.startswith(f"3 episodes ({data.num_frames} frames) in "), line
    assert f"from {attempts} attempts ({attempts - 3} failed)" in line, line


def test_progress_is_reported_per_attempt_from_the_workers(tmp_path):
    """``on_progress`` hears every attempt, from worker processes too (two shards of three
    attempts run side by side): kept rises one episode at a time to the episodes asked for;
    the report counts the dataset's episodes and the attempts they took."""
    seen = []
    info = generate(GenerateConfig(task=TASK, out=tmp_path / "p", episodes=4, workers=2,
                                   image_size=(32, 32), shard_attempts=3, progress=False),
                    on_progress=seen.append)
    kept = [p.kept for p in seen]
    assert kept[-1] == 4 and all(b - a in (0, 1) for a, b in pairwise(kept)), kept
    assert len(seen) >= 4 and seen[-1].attempts >= 4 + seen[-1].failed
    data = SandboxDataset(tmp_path / "p")
    report = info["_report"]
    assert report["kept"] == data.num_episodes == 4
    assert report["attempts"] == data.meta(3)["attempt"] + 1
    assert report["failed"] == report["attempts"] - 4


def test_a_dataset_is_extended_with_the_shard_size_it_was_started_with(tmp_path):
    """Without a shard size the run continues a dataset at the one recorded in it (here 2,
    where 3 episodes on their own would get 1), so extending needs no --shard-attempts."""
    cfg = dict(task=TASK, out=tmp_path / "x", split="val", image_size=(32, 32),
               progress=False)
    generate(GenerateConfig(episodes=2, shard_attempts=2, **cfg))
    info = generate(GenerateConfig(episodes=3, **cfg))
    assert info["total_episodes"] == 3
    assert json.loads((tmp_path / "x" / "generate.json").read_text())["shard_attempts"] == 2
    with pytest.raises(ValueError, match="other settings"):
        generate(GenerateConfig(episodes=3, shard_attempts=1, **cfg))
