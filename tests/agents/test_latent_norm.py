"""The map between slot space and SlotDiT's diffusion space: whitening gives unit, uncorrelated
directions and inverts exactly; checkpoints store and restore it, older ones by their scale."""

import json

import pytest
import torch

from agents.slotdit.latent_norm import LatentNorm
from agents.slotdit.predictor import load_predictor
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.state_slots import state_slots
from tests.agents.test_slotdit_training import DIFF, TINY


def _skewed(n=4000, d=6, seed=0):
    """Latents like the image slots': one direction of large variance, the rest small."""
    g = torch.Generator().manual_seed(seed)
    scales = torch.tensor([6.0, 1.0, 0.3, 0.1, 0.03, 0.01])[:d]
    mix = torch.linalg.qr(torch.randn(d, d, generator=g))[0]
    return (torch.randn(n, 3, d, generator=g) * scales) @ mix.T + 2.0


def test_whitening_gives_unit_uncorrelated_directions_and_inverts():
    x = _skewed()
    norm = LatentNorm.fit(x, "whiten")
    z = norm.encode(x).reshape(-1, x.shape[-1])
    assert torch.allclose(torch.cov(z.T), torch.eye(x.shape[-1]), atol=1e-2)   # up to the floor
    assert torch.allclose(norm.decode(norm.encode(x)), x, atol=1e-4)
    # one scalar leaves the small directions small
    scale = LatentNorm.fit(x, "scale")
    assert scale.gain[0].item() == pytest.approx(1 / x.double().std().item(), rel=1e-5)
    var = torch.cov(scale.encode(x).reshape(-1, x.shape[-1]).T)
    assert torch.linalg.eigvalsh(var).min() < 1e-4
    # a gain raises the data against the unit noise by that factor, and still inverts
    for kind in ("scale", "whiten"):
        shifted = LatentNorm.fit(x, kind, gain=3.0)
        assert torch.allclose(shifted.encode(x), 3.0 * LatentNorm.fit(x, kind).encode(x),
                              atol=1e-4)
        assert torch.allclose(shifted.decode(shifted.encode(x)), x, atol=1e-4)
    with pytest.raises(ValueError, match="latent_gain must be positive"):
        LatentNorm.fit(x, "scale", gain=0.0)


def test_the_map_round_trips_through_a_config_and_refuses_bad_ones():
    x = _skewed()
    for kind in ("scale", "whiten"):
        norm = LatentNorm.fit(x, kind)
        back = LatentNorm.from_config({"latent_norm": json.loads(json.dumps(norm.to_dict()))}, 6)
        assert back.kind == kind
        assert torch.allclose(back.encode(x), norm.encode(x), atol=1e-5)
    legacy = LatentNorm.from_config({"latent_scale": 0.5}, 6)        # checkpoints before it
    assert torch.allclose(legacy.encode(x), x * 0.5)
    with pytest.raises(ValueError, match="scale, whiten"):
        LatentNorm.fit(x, "pca")
    with pytest.raises(ValueError, match="scale, whiten"):
        LatentNorm.from_config({"latent_norm": {"kind": "zca"}}, 6)
    with pytest.raises(ValueError, match="the DiT reads 8-D slots"):
        LatentNorm.from_config({"latent_norm": LatentNorm.fit(x, "whiten").to_dict()}, 8)


def test_a_whitened_run_saves_its_map_and_a_fine_tune_of_another_kind_refits(lt_dataset,
                                                                             tmp_path):
    lat = state_slots(lt_dataset, progress=False)
    path = lat.save(tmp_path / "state.safetensors")
    tcfg = TrainConfig(steps=2, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1, latent_norm="whiten")
    train_slotdit(path, tmp_path / "w", TINY, DIFF, tcfg, progress=False)
    pred = load_predictor(tmp_path / "w")
    fitted = LatentNorm.fit(lat.split(list(range(lat.num_episodes - 1))).slots, "whiten")
    assert pred.norm.kind == "whiten"
    for field in ("mean", "basis", "gain"):          # fitted on the training episodes
        assert torch.equal(getattr(pred.norm, field), getattr(fitted, field)), field
    futures = pred.rollout(lat.slots[None, :1], 3, [lat.instructions[0]])
    assert futures.shape == (1, 3, *lat.slots.shape[1:]) and torch.isfinite(futures).all()
    # from a whitened init a scale run refits its own map; a whiten run keeps the init's
    scaled = TrainConfig(**{**tcfg.__dict__, "latent_norm": "scale"})
    train_slotdit(path, tmp_path / "s", TINY, DIFF, scaled, progress=False, init=tmp_path / "w")
    assert load_predictor(tmp_path / "s").norm.kind == "scale"
    train_slotdit(path, tmp_path / "k", TINY, DIFF, tcfg, progress=False, init=tmp_path / "w")
    assert torch.equal(load_predictor(tmp_path / "k").norm.basis, pred.norm.basis)
    # a gain refits the map at that gain, whatever the init's
    louder = TrainConfig(**{**scaled.__dict__, "latent_gain": 2.0})
    train_slotdit(path, tmp_path / "g", TINY, DIFF, louder, progress=False, init=tmp_path / "s")
    assert load_predictor(tmp_path / "g").norm.gain[0].item() == pytest.approx(
        2.0 * load_predictor(tmp_path / "s").norm.gain[0].item(), rel=1e-5)
