"""Imagined latents (a trained SlotDiT's plans on dataset frames, with the actions really taken)
and training the IDM on them beside the true latents, fine-tuned from an init."""

import json
import subprocess
import sys

import pytest
import torch

from agents.checkpoint import CheckpointError, weights_digest
from agents.idm.model import IDMConfig
from agents.idm.train import train_idm, transitions
from agents.latents import Latents
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import DiTConfig
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.state_slots import state_slots

TINY_IDM = IDMConfig(width=32, depth=1, heads=2, mlp=64)


@pytest.fixture(scope="module")
def trained(lt_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("imagined")
    lat_path = state_slots(lt_dataset, progress=False).save(root / "state.safetensors")
    train_slotdit(lat_path, root / "dit", DiTConfig(preset="tiny", hidden=32, depth=1, heads=2,
                                                    window=4),
                  DiffusionConfig(window=4, history=2),
                  TrainConfig(steps=2, batch_size=4, val_episodes=2, val_sampling_steps=2,
                              warmup_steps=1), progress=False)
    return root, lat_path


def _imagine(root, lat_path, out, seed=0, plans=5):
    return subprocess.run([sys.executable, "-m", "agents", "imagine-latents", "--latents",
                           str(lat_path), "--predictor", str(root / "dit"), "--out", str(out),
                           "--plans", str(plans), "--horizon", "3", "--sampling-steps", "2",
                           "--batch-size", "2", "--seed", str(seed), "--no-progress"],
                          capture_output=True, text=True, timeout=300)


def test_plans_start_on_dataset_frames_and_carry_the_actions_taken(trained):
    root, lat_path = trained
    proc = _imagine(root, lat_path, root / "imag.safetensors")
    assert proc.returncode == 0, proc.stderr
    true, imag = Latents.load(lat_path), Latents.load(root / "imag.safetensors")
    assert imag.num_episodes == 5 and all(imag.length(e) == 4 for e in range(5))
    assert imag.spec["imagined_by"] == str(root / "dit") and imag.spec["sampling_steps"] == 2
    for e in range(5):
        first = imag.slots[imag.episode(e)][0]
        rows = torch.nonzero((true.slots == first).flatten(1).all(1)).flatten()
        assert len(rows) >= 1                           # the observed frame is a real one
        t = int(rows[0])
        acts = imag.actions[imag.episode(e)]
        assert torch.equal(acts[:3], true.actions[t:t + 3])       # a_t .. a_{t+2}
        assert imag.instructions[e] in true.instructions
        assert not torch.equal(imag.slots[imag.episode(e)][1:], true.slots[t + 1:t + 4])
    again = root / "again.safetensors"
    assert _imagine(root, lat_path, again).returncode == 0
    assert torch.equal(Latents.load(again).slots, imag.slots)    # seeded: the same plans
    assert _imagine(root, lat_path, root / "other.safetensors", seed=1).returncode == 0
    assert not torch.equal(Latents.load(root / "other.safetensors").slots, imag.slots)
    bad = _imagine(root, lat_path, root / "bad.safetensors", plans=0)
    assert bad.returncode != 0 and "plans" in bad.stderr
    assert not (root / "bad.safetensors").exists()


def test_idm_trains_on_true_and_imagined_latents_from_an_init(trained, tmp_path):
    root, lat_path = trained
    imag = root / "imag.safetensors"
    if not imag.exists():
        assert _imagine(root, lat_path, imag).returncode == 0
    base = train_idm(lat_path, tmp_path / "base", TINY_IDM, steps=2, batch_size=4,
                     val_latents=lat_path, progress=False)
    both = train_idm([lat_path, imag], tmp_path / "both", TINY_IDM, steps=2, batch_size=4,
                     lr=0.0, val_latents=[imag], progress=False, init=tmp_path / "base")
    assert both["transitions"] == len(transitions(Latents.load(imag))) == 5 * 3
    meta = json.loads((tmp_path / "both" / "config.json").read_text())
    assert meta["train_transitions"] == (len(transitions(Latents.load(lat_path)))
                                         + len(transitions(Latents.load(imag))))
    assert meta["latents_file"] == f"{lat_path},{imag}"
    assert meta["init"]["weights_sha256"] == weights_digest(tmp_path / "base")
    assert meta["init"]["trained_steps"] == base["step"]
    from safetensors.torch import load_file

    a, b = (load_file(str(tmp_path / r / "model.safetensors")) for r in ("base", "both"))
    assert all(torch.equal(a[k], b[k]) for k in a)               # lr 0: the init's weights
    with pytest.raises(CheckpointError, match="width 32 there, 64 here"):
        train_idm(lat_path, tmp_path / "wide", TINY_IDM.with_(width=64), steps=1,
                  progress=False, init=tmp_path / "base")
    with pytest.raises(ValueError, match="another init"):
        train_idm(lat_path, tmp_path / "both", TINY_IDM, steps=3, progress=False)
