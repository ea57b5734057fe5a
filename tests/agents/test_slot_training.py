"""train-slots and eval-slots on a real generated dataset: logs, pictures, resume, scores."""

import csv
import json
import subprocess
import sys

import pytest
import torch

from agents.checkpoint import framing, image_size
from agents.slots.clips import EpisodeClips
from agents.slots.train import load_model, train_slots


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_train_resume_and_score_through_the_cli(lt_dataset, tiny_slots, tmp_path):
    out = tmp_path / "run"
    short = tiny_slots.with_(total_steps=6)
    result = train_slots(short, lt_dataset, out, val_every=3, ckpt_every=3, log_every=1,
                         val_clips=4, progress=False, max_minutes=None)
    assert result["step"] == 6
    rows = _rows(out / "train.csv")
    assert [int(r["step"]) for r in rows] == list(range(1, 7))
    assert all(float(r["mask_loss"]) > 0 for r in rows)
    val = _rows(out / "val.csv")
    assert [int(r["step"]) for r in val] == [3, 6]
    assert (out / "pictures" / "val_000003.png").is_file() and (out / "val_latest.png").is_file()
    first = load_model(out)
    # a second run with more steps resumes at step 6 and appends
    with pytest.raises(ValueError, match="another config"):
        train_slots(short.with_(num_slots=7), lt_dataset, out, progress=False)
    train_slots(tiny_slots.with_(total_steps=8), lt_dataset, out, val_every=4, ckpt_every=4,
                log_every=1, val_clips=4, progress=False)
    assert [int(r["step"]) for r in _rows(out / "train.csv")][-2:] == [7, 8]
    assert json.loads((out / "config.json").read_text())["steps"] == 8
    second = load_model(out)
    assert any(not torch.equal(a, b) for a, b in
               zip(first.state_dict().values(), second.state_dict().values()))
    proc = subprocess.run([sys.executable, "-m", "agents", "eval-slots", str(out), "--data",
                           str(lt_dataset), "--clips", "5", "--json", str(tmp_path / "s.json"),
                           "--picture", str(tmp_path / "s.png")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    scores = json.loads((tmp_path / "s.json").read_text())
    for key in ("fg_ari", "fg_ari_video", "mbo", "miou", "psnr", "objects_owned"):
        assert key in scores
    assert 0 < scores["psnr"] < 60 and scores["clips"] == 5
    assert scores["method"].startswith("mask-supervised slots")
    assert (tmp_path / "s.png").stat().st_size > 1000
    shipped = tmp_path / "shipped"
    (tmp_path / "scores.json").write_text(json.dumps({"fg_ari": scores["fg_ari"]}))
    proc = subprocess.run([sys.executable, "-m", "agents", "ship", str(out), "--dest",
                           str(shipped), "--scores", str(tmp_path / "scores.json"),
                           "--command", "python -m agents train-slots ...", "--dtype", "float16"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((shipped / "manifest.json").read_text())
    assert manifest["method"].startswith("mask-supervised slots") and manifest["trained_steps"] == 8
    assert manifest["reproduce"] == ["python -m agents train-slots ..."]
    assert manifest["scores"]["fg_ari"] == scores["fg_ari"]
    assert manifest["task"] == "lt-block4-b2b" and manifest["image_size"] == [96, 96]
    # the camera an agent observes with: from the manifest, or (an unshipped run) its data
    assert image_size(shipped) == image_size(out) == (96, 96)
    assert framing(shipped) == framing(out) == "crop"
    half = load_model(shipped)
    gen = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    clip = EpisodeClips.load(lt_dataset, half.cfg, 1, progress=False).frames[0][None, :3]
    assert torch.allclose(half.encode(clip, gen(), preprocessed=True),
                          second.encode(clip, gen(), preprocessed=True), atol=0.05)

    from agents.curves import plot_curves

    png = plot_curves({"run": out}, "fg_ari", tmp_path / "curve.png", target=0.9)
    assert png.stat().st_size > 5000
    with pytest.raises(ValueError, match="no column 'nope'"):
        plot_curves({"run": out}, "nope", tmp_path / "x.png")
    assert plot_curves({"run": out}, "fg_ari/mbo", tmp_path / "ratio.png").stat().st_size > 5000
    with pytest.raises(ValueError, match="no column 'nope'"):
        plot_curves({"run": out}, "fg_ari/nope", tmp_path / "x.png")
    bad = subprocess.run([sys.executable, "-m", "agents", "eval-slots", str(tmp_path / "nope"),
                          "--data", str(lt_dataset)], capture_output=True, text=True)
    assert bad.returncode != 0 and "does not exist" in bad.stderr


def test_clips_hold_preprocessed_frames_and_robot_labels(lt_dataset, tiny_slots):
    clips = EpisodeClips.load(lt_dataset, tiny_slots, progress=False)
    assert len(clips.frames) == 6
    assert clips.frames[0].shape[1:] == (3, *tiny_slots.image_size)
    assert clips.frames[0].dtype == torch.uint8
    values = set(torch.unique(torch.cat([lab.flatten() for lab in clips.labels])).tolist())
    assert 255 in values and {1, 2, 3, 4} & values
