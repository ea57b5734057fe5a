"""The inverse dynamics model: shapes, the [ACT] readout, and learning actions from real
state-slot transitions better than a mean predictor on held-out episodes."""

import json

import pytest
import torch

from agents.idm.model import IDMConfig, InverseDynamics
from agents.idm.train import load_idm, train_idm, transitions
from agents.slotdit.latents import Latents, state_slots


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
                    steps=300, batch_size=32, lr=1e-3, val_latents=val, val_every=100,
                    progress=False)
    assert res["transitions"] == len(transitions(Latents.load(val)))
    assert res["ratio"] < 0.5, res
    model = load_idm(tmp_path / "idm")
    meta = json.loads((tmp_path / "idm" / "config.json").read_text())
    assert meta["kind"] == "idm" and meta["validation"]["ratio"] == pytest.approx(res["ratio"])
    assert model.cfg.action_dim == 2
