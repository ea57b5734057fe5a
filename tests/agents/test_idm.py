"""The inverse dynamics model: shapes, the [ACT] readout, learning actions from real
state-slot transitions better than a mean predictor on held-out episodes, and CLIPort's
(first, last) frame pairs of each pick-and-place."""

import json

import numpy as np
import pytest
import torch

from agents.checkpoint import CheckpointError
from agents.idm.model import IDMConfig, InverseDynamics
from agents.idm.train import evaluate, load_idm, train_idm, transitions
from agents.latents import Latents
from agents.state_slots import state_slots


def test_shapes_equivariance_and_units():
    torch.manual_seed(0)
    model = InverseDynamics(IDMConfig(slot_dim=6, num_slots=3, width=32, depth=2, heads=4,
                                      mlp=64)).eval()
    slots = torch.randn(4, 2, 3, 6)
    out = model(slots)
    assert out.shape == (4, 1, 2)
    perm = torch.tensor([2, 0, 1])
    assert torch.allclose(model(slots[:, :, perm]), out, atol=1e-5)   # a set of slots
    assert not torch.allclose(model(slots.flip(1)), out, atol=1e-4)   # time is ordered
    model.set_action_stats(torch.tensor([[1.0, 10.0], [3.0, 30.0]]))
    target = torch.tensor([[[2.0, 20.0]]]).expand(4, 1, 2)
    with torch.no_grad():
        assert float(model.loss(slots, target)) == pytest.approx(
            float((model.normalised(slots) ** 2).mean()), rel=1e-5)
    with pytest.raises(ValueError, match="2 frames of 6-d"):
        model(torch.randn(4, 3, 3, 6))


def test_learns_held_out_actions_better_than_the_mean(lt_dataset, tmp_path):
    lat = state_slots(lt_dataset, progress=False)
    train = lat.split([0, 1, 2, 3, 4]).save(tmp_path / "train.safetensors")
    val = lat.split([5]).save(tmp_path / "val.safetensors")
    res = train_idm(train, tmp_path / "idm", IDMConfig(width=64, depth=2, heads=4, mlp=128),
                    steps=600, batch_size=32, lr=1e-3, val_latents=val, val_every=200,
                    progress=False)
    assert res["transitions"] == len(transitions(Latents.load(val)))
    assert res["ratio"] < 0.5, res
    model = load_idm(tmp_path / "idm")
    meta = json.loads((tmp_path / "idm" / "config.json").read_text())
    assert meta["kind"] == "idm" and meta["validation"]["ratio"] == pytest.approx(res["ratio"])
    assert model.cfg.action_dim == 2
    config = tmp_path / "idm" / "config.json"          # a config that does not fit the model
    config.write_text(json.dumps({**meta, "config": {**meta["config"], "depht": 2}}))
    with pytest.raises(CheckpointError, match=r"idm: bad IDM config: unknown IDMConfig keys "
                                              r"\['depht'\]"):
        load_idm(tmp_path / "idm")


def test_a_deadline_stop_records_the_validation_of_the_weights_it_saves(lt_dataset, tmp_path,
                                                                       stepping_clock):
    """``max_minutes`` may stop training between two validations (here, by ``stepping_clock``,
    after step 3); the checkpoint then records a validation of its own weights, not the last one
    measured before them."""
    lat = state_slots(lt_dataset, progress=False)
    train = lat.split([0, 1, 2, 3, 4]).save(tmp_path / "train.safetensors")
    val = lat.split([5]).save(tmp_path / "val.safetensors")
    res = train_idm(train, tmp_path / "idm", IDMConfig(width=32, depth=1, heads=2, mlp=64),
                    steps=50, batch_size=8, lr=1e-3, val_latents=val, val_every=2,
                    max_minutes=8 / 60, progress=False)
    assert 2 < res["step"] < 50 and res["step"] % 2 == 1, res   # stopped between validations
    meta = json.loads((tmp_path / "idm" / "config.json").read_text())
    assert meta["steps"] == res["step"]
    mse = evaluate(load_idm(tmp_path / "idm"), Latents.load(val), torch.zeros(2))["mse"]
    assert meta["validation"]["mse"] == pytest.approx(mse, rel=1e-6)


def test_cliport_pairs_first_and_last_frame_of_each_pick_and_place(tmp_path):
    """CLIPort rows carry their pick-and-place's action; the IDM sees the first frame of each
    one and the settled frame after it, and learns the 6-D pick + place (``auto`` chooses this
    from the action size)."""
    from sandbox.dataset.generator import GenerateConfig, generate
    from sandbox.dataset.reader import SandboxDataset

    root = tmp_path / "cliport"
    generate(GenerateConfig(task="cliport-seen", out=root, episodes=2, image_size=(48, 64),
                            shard_attempts=3, progress=False))
    lat = state_slots(root, progress=False)
    pairs = transitions(lat, "first_last")
    data = SandboxDataset(root)
    expected = []
    for e in range(data.num_episodes):       # (first row of primitive p, first row of p + 1)
        first = np.flatnonzero(np.diff(data.table(e)["primitive_index"], prepend=-1))
        expected += [(a, b) for a, b in zip(first[:-1] + int(lat.offsets[e]),
                                            first[1:] + int(lat.offsets[e]))]
    assert [tuple(p) for p in pairs.tolist()] == expected and len(expected) >= 2
    for a, b in pairs:                       # the action held over the pick-and-place
        assert torch.equal(lat.actions[a], lat.actions[b - 1])
    path = lat.save(tmp_path / "lat.safetensors")
    res = train_idm(path, tmp_path / "idm", IDMConfig(width=32, depth=1, heads=2, mlp=64),
                    steps=4, batch_size=4, val_latents=path, val_every=4, progress=False)
    assert res["transitions"] == len(pairs)
    meta = json.loads((tmp_path / "idm" / "config.json").read_text())
    assert meta["pairs"] == "first_last" and load_idm(tmp_path / "idm").cfg.action_dim == 6
    with pytest.raises(ValueError, match="trained on first_last pairs, not consecutive"):
        train_idm(path, tmp_path / "idm", pairs="consecutive", progress=False)
    with pytest.raises(ValueError, match="unknown pairs 'middle'; valid: auto, consecutive"):
        train_idm(path, tmp_path / "bad", pairs="middle", progress=False)
    # first_ahead: the same first frames, each with the frame 60 later (the last if sooner:
    # a pick-and-place takes at most 50 frames, so the last one's pair ends there)
    ahead = transitions(lat, "first_ahead", ahead=60)
    assert np.array_equal(ahead[:, 0], pairs[:, 0])
    offsets = lat.offsets.numpy()
    ends = offsets[np.searchsorted(offsets, pairs[:, 0], side="right")] - 1   # episode's last
    assert np.array_equal(ahead[:, 1], np.minimum(pairs[:, 0] + 60, ends))
    assert (ahead[:, 1] == ends).any()
    train_idm(path, tmp_path / "ahead", IDMConfig(width=32, depth=1, heads=2, mlp=64), steps=2,
              batch_size=4, val_latents=path, val_every=2, progress=False,
              pairs="first_ahead", ahead=30)
    meta = json.loads((tmp_path / "ahead" / "config.json").read_text())
    assert (meta["pairs"], meta["ahead"]) == ("first_ahead", 30)
    assert load_idm(tmp_path / "ahead").pairing == {"pairs": "first_ahead", "ahead": 30}
    with pytest.raises(ValueError, match=r"first_ahead pairs need ahead"):
        transitions(lat, "first_ahead")
    from agents.__main__ import main

    with pytest.raises(SystemExit, match=r"--pairs / --ahead: first_ahead pairs need ahead"):
        main(["train-idm", "--latents", str(path), "--out", str(tmp_path / "cli"), "--pairs",
              "first_ahead", "--no-malloc-tuning"])
    assert not (tmp_path / "cli").exists()
    with pytest.raises(ValueError, match=r"trained on first_ahead \(ahead 30\) pairs, not "
                                         r"first_ahead \(ahead 12\)"):
        train_idm(path, tmp_path / "ahead", pairs="first_ahead", ahead=12, progress=False)
