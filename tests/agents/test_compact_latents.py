"""Compact latents (``agents.compact_map``, ``compact-latents``): the map is exact on the
directions it keeps, the int8 file stores them to within half a step at about a quarter of a
byte per float32 value, the map travels with the latents and refuses tampering, the trainers
read a cache as any latents, and an agent's observer gives the values its models were trained
on."""

from __future__ import annotations

import json

import pytest
import torch

from agents.cli import main as agents_main
from agents.compact_map import CompactMap, dequantize, quantize
from agents.control.observers import ImageObserver
from agents.latents import Latents, episode_offsets
from agents.slots.encode import encode_slots
from agents.slots.model import SlotModel
from sandbox.dataset.reader import SandboxDataset


def _subspace_slots(n: int = 4000, k: int = 5, dim: int = 32) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    basis = torch.randn(k, dim, generator=g)
    values = torch.randn(n, 7, k, generator=g) * torch.linspace(4.0, 0.5, k)
    return values @ basis + torch.randn(dim, generator=g)


def test_the_map_is_exact_on_the_kept_directions_and_fitted_the_same_way_twice():
    x = _subspace_slots()
    cmap = CompactMap.fit(x, 5)
    assert torch.allclose(cmap.decode(cmap.encode(x)), x, atol=1e-4)
    assert torch.allclose(cmap.components @ cmap.components.T, torch.eye(5), atol=1e-5)
    assert abs(float(cmap.explained.sum()) - 1.0) < 1e-5
    assert torch.all(cmap.explained[:-1] >= cmap.explained[1:])
    again = CompactMap.fit(x, 5)
    assert torch.equal(again.components, cmap.components) and torch.equal(again.mean, cmap.mean)
    fewer = CompactMap.fit(x, 3)             # what dropping directions costs
    lost = (fewer.decode(fewer.encode(x)) - x).pow(2).sum() / (x - x.mean((0, 1))).pow(2).sum()
    assert abs(float(lost) - (1 - float(fewer.explained.sum()))) < 1e-3
    with pytest.raises(ValueError, match="k must be between 1 and the slot size 32"):
        CompactMap.fit(x, 33)


def test_a_compact_file_keeps_the_values_to_half_a_step_and_carries_its_map(tmp_path):
    x = _subspace_slots()
    lat = Latents(x, episode_offsets([40] * 100), torch.randn(4000, 2), torch.rand(4000, 2),
                  [f"push {i}" for i in range(100)], {"representation": "slots"})
    cmap = CompactMap.fit(x, 5)
    small = lat.compacted(cmap)
    full_path, path = lat.save(tmp_path / "full.safetensors"), small.save(tmp_path / "c.safetensors")
    assert path.stat().st_size < 0.05 * full_path.stat().st_size
    back = Latents.load(path)
    _, scale = quantize(small.slots)
    assert torch.all((back.slots - small.slots).abs() <= scale / 2 + 1e-6)
    assert torch.allclose(back.actions, lat.actions, atol=2e-3)
    assert back.instructions == lat.instructions and back.spec["slot_dim"] == 5
    theirs = CompactMap.from_spec(back.spec["compact"])
    assert torch.equal(theirs.components, cmap.components)
    tampered = json.loads(json.dumps(back.spec["compact"]))
    tampered["mean"][0] += 1e-3
    with pytest.raises(ValueError, match="do not match its sha256"):
        CompactMap.from_spec(tampered)
    with pytest.raises(ValueError, match="compact already"):
        small.compacted(cmap)
    codes, scale = quantize(small.slots)
    assert codes.dtype == torch.int8 and torch.equal(dequantize(codes, scale), back.slots)


def test_a_cache_of_real_slots_trains_the_idm_and_the_observer_sees_what_it_was_trained_on(
        lt_dataset, tiny_slots, tmp_path):
    model = SlotModel(tiny_slots).eval()
    lat = encode_slots(model, lt_dataset, "tiny", seed=3, max_episodes=4, progress=False)
    lat.split([0, 1, 2]).save(tmp_path / "train.safetensors")
    lat.split([3]).save(tmp_path / "val.safetensors")
    cache = tmp_path / "cache"
    args = ["compact-latents", "--latents", str(tmp_path / "train.safetensors"),
            "--val-latents", str(tmp_path / "val.safetensors"), "--k", "6", "--out", str(cache)]
    assert agents_main(args) == 0
    manifest = json.loads((cache / "manifest.json").read_text())
    assert manifest["k"] == 6 and manifest["files"]["train"]["episodes"] == 3
    assert 0.5 < manifest["explained_total"] <= 1.0
    with pytest.raises(SystemExit, match="holds a cache already"):
        agents_main(args)
    # the trainers read the cache as any latents
    assert agents_main(["train-idm", "--latents", str(cache / "train.safetensors"),
                        "--val-latents", str(cache / "val.safetensors"), "--out",
                        str(tmp_path / "idm"), "--steps", "3", "--no-progress"]) == 0
    # an agent's observer maps its slot model's slots as the cache holds them
    train = Latents.load(cache / "train.safetensors")
    cmap = CompactMap.from_spec(train.spec["compact"])
    observer = ImageObserver(model, None, seed=3 * 1_000_003 + 1, encode="recurrent",
                             compact=cmap)
    frames = SandboxDataset(lt_dataset).frames(1)
    seen = [observer.reset({"rgb": frames[0]}, {})]
    seen += [observer.observe({"rgb": f}) for f in frames[1:]]
    _, scale = quantize(cmap.encode(lat.split([0, 1, 2]).slots))
    # the cache's frames were quantised to uint8 at the model's size and its values to int8
    diff = (torch.stack(seen) - train.slots[train.episode(1)]).abs()
    assert torch.all(diff <= scale / 2 + 0.02), float(diff.max())   # values span about +-2.5
