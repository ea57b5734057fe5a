"""The stage-1 slot model: shapes, permutation equivariance, frame-by-frame encoding, learning,
checkpoints and the DINOv2 path (a tiny randomly initialised config of the same class)."""

import json

import numpy as np
import pytest
import torch

from agents import checkpoint as ckpt
from agents.slots.config import PRESETS, SlotConfig, preset
from agents.slots.model import SlotModel, preprocess
from agents.slots.train import load_model, save_model


def _frames(cfg, b=2, t=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (b, t, 3, 40, 48), generator=g, dtype=torch.uint8)


def test_shapes_and_masks_sum_to_one(tiny_slots):
    model = SlotModel(tiny_slots)
    frames = _frames(tiny_slots)
    slots = model.encode(frames)
    s, d = tiny_slots.num_slots, tiny_slots.slot_dim
    assert slots.shape == (2, 3, s, d)
    recon, masks = model.decode(slots)
    assert recon.shape == (2, 3, 3, *tiny_slots.image_size)
    assert masks.shape == (2, 3, s, *model.grid)
    assert torch.allclose(masks.sum(2), torch.ones(()), atol=1e-5)
    assert recon.min() >= 0 and recon.max() <= 1
    up = model.masks_at_image_size(masks)
    assert up.shape == (2, 3, s, *tiny_slots.image_size)
    assert torch.allclose(up.sum(2), torch.ones(()), atol=1e-4)


@pytest.mark.parametrize("pos", ["learned", "coords", "relative"])
def test_decoder_is_slot_permutation_equivariant(tiny_slots, pos):
    model = SlotModel(tiny_slots.with_(decoder_pos=pos)).eval()
    slots = torch.randn(2, 3, tiny_slots.num_slots, tiny_slots.slot_dim)
    perm = torch.randperm(tiny_slots.num_slots)
    recon, masks = model.decode(slots)
    recon_p, masks_p = model.decode(slots[:, :, perm])
    assert torch.allclose(recon, recon_p, atol=1e-5)
    assert torch.allclose(masks[:, :, perm], masks_p, atol=1e-6)


def test_slot_attention_and_transition_equivariant_to_permuted_initial_slots(tiny_slots):
    model = SlotModel(tiny_slots).eval()
    x = model.project(model.features(_frames(tiny_slots)[:, 0]))
    init = torch.randn(2, tiny_slots.num_slots, tiny_slots.slot_dim)
    perm = torch.randperm(tiny_slots.num_slots)
    out, attn = model.slot_attention(x, init, 3)
    out_p, attn_p = model.slot_attention(x, init[:, perm], 3)
    assert len(attn) == 3
    assert torch.allclose(out[:, perm], out_p, atol=1e-5)
    for a, a_p in zip(attn, attn_p):
        assert torch.allclose(a[:, perm], a_p, atol=1e-6)
    assert torch.allclose(model.transition(init)[:, perm], model.transition(init[:, perm]),
                          atol=1e-5)


def test_encode_frame_by_frame_equals_encode_on_the_clip(tiny_slots):
    model = SlotModel(tiny_slots).eval()
    frames = _frames(tiny_slots, t=4)
    clip = model.encode(frames, generator=torch.Generator().manual_seed(7))
    gen = torch.Generator().manual_seed(7)
    prev, steps = None, []
    for t in range(frames.shape[1]):
        prev, _ = model.encode_step(frames[:, t], prev, generator=gen)
        steps.append(prev)
    assert torch.allclose(clip, torch.stack(steps, 1), atol=1e-6)
    # later frames depend on the previous slots (the transition), not only on the image
    again, _ = model.encode_step(frames[:, 1], None, generator=torch.Generator().manual_seed(7))
    assert not torch.allclose(again, clip[:, 1], atol=1e-3)


def test_loss_falls_when_overfitting_one_clip(tiny_slots):
    cfg = tiny_slots.with_(mask_supervision=False)
    model = SlotModel(cfg)
    frames = _frames(cfg, b=1, t=3)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for i in range(60):
        out = model(frames, generator=torch.Generator().manual_seed(0))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(float(out["loss"].detach()))
    assert losses[-1] < 0.6 * losses[0], losses[::10]


def test_preprocess_crops_then_resizes(tiny_slots):
    frames = torch.zeros(1, 3, 100, 50, dtype=torch.uint8)
    frames[:, :, :12] = 255                     # above the crop (top 12%)
    x = preprocess(tiny_slots, frames)
    assert x.shape == (1, 3, *tiny_slots.image_size)
    assert float(x.max()) < 0.05


def test_checkpoint_round_trip_and_clear_errors(tiny_slots, tmp_path):
    model = SlotModel(tiny_slots).eval()
    save_model(tmp_path / "c", model, task="lt-block4-b2b")
    loaded = load_model(tmp_path / "c")
    frames = _frames(tiny_slots)
    a = model.encode(frames, generator=torch.Generator().manual_seed(1))
    b = loaded.encode(frames, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    assert loaded.cfg == tiny_slots
    meta = json.loads((tmp_path / "c" / "config.json").read_text())
    assert meta["method"].startswith("mask-supervised slots") and meta["task"] == "lt-block4-b2b"
    with pytest.raises(ckpt.CheckpointError, match="does not exist"):
        load_model(tmp_path / "missing")
    (tmp_path / "c" / "model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ckpt.CheckpointError, match="cannot be read"):
        load_model(tmp_path / "c")
    ckpt.save_config(tmp_path / "d", "idm", {})
    with pytest.raises(ckpt.CheckpointError, match="holds a 'idm' model, expected 'slots'"):
        load_model(tmp_path / "d")
    bigger = SlotModel(tiny_slots.with_(slot_dim=32))
    save_model(tmp_path / "e", bigger)
    cfg_path = tmp_path / "e" / "config.json"
    meta = json.loads(cfg_path.read_text())
    meta["config"]["slot_dim"] = 16
    cfg_path.write_text(json.dumps(meta))
    with pytest.raises(ckpt.CheckpointError, match="does not match the model"):
        load_model(tmp_path / "e")


def test_config_validation_and_presets():
    assert PRESETS["paper"].encoder == "dinov2" and PRESETS["paper"].num_slots == 8
    assert PRESETS["paper"].slot_dim == 128 and PRESETS["paper"].image_size == (224, 224)
    assert not PRESETS["paper"].mask_supervision and PRESETS["cpu"].mask_supervision
    assert PRESETS["paper-cliport"].num_slots == 10
    assert PRESETS["paper-cliport"].image_size == (336, 336)
    assert PRESETS["cpu-cliport"].warmup_order == "centre" and PRESETS["cpu-cliport"].num_slots == 14
    with pytest.raises(ValueError, match="valid: cpu"):
        preset("huge")
    with pytest.raises(ValueError, match="crop"):
        SlotConfig(crop=(0.5, 0.2, 0.0, 1.0))
    with pytest.raises(ValueError, match="collapse"):
        SlotConfig(feature_loss_weight=1.0)
    with pytest.raises(ValueError, match="unknown SlotConfig keys"):
        SlotConfig.from_dict({"slots": 3})
    with pytest.raises(ValueError, match="per-slot"):
        SlotConfig(fixed_order_steps=10)
    with pytest.raises(ValueError, match="valid: label, centre"):
        SlotConfig(warmup_order="nearest")
    with pytest.raises(ValueError, match="decoder_pos='relative'"):
        SlotConfig(warmup_order="centre", decoder_pos="learned")
    assert PRESETS["cpu"].slot_init == "per-slot" and PRESETS["paper"].slot_init == "shared"
    assert PRESETS["cpu-unsupervised"].slot_init == "shared"


def test_per_slot_initial_slots_are_distinct_learned_queries(tiny_slots):
    model = SlotModel(tiny_slots.with_(slot_init="per-slot"))
    assert model.init.mu.shape == (1, tiny_slots.num_slots, tiny_slots.slot_dim)
    init = model.init(2, torch.Generator().manual_seed(0))
    assert init.shape == (2, tiny_slots.num_slots, tiny_slots.slot_dim)
    assert (init[0, 0] - init[0, 1]).abs().mean() > 0.1
    shared = SlotModel(tiny_slots).init
    assert shared.mu.shape == (1, 1, tiny_slots.slot_dim)


def test_dinov2_path_with_a_tiny_random_config(tmp_path):
    from transformers import Dinov2Config, Dinov2Model

    from agents.slots.dinov2 import load_dinov2

    torch.manual_seed(0)
    folder = tmp_path / "dinov2-tiny"
    Dinov2Model(Dinov2Config(hidden_size=32, num_hidden_layers=2, num_attention_heads=2,
                             intermediate_size=64, patch_size=4, image_size=16)
                ).save_pretrained(folder)
    cfg = SlotConfig(preset="paper-tiny", image_size=(16, 16), encoder="dinov2",
                     dinov2_path=str(folder), feature_dim=32, num_slots=4, slot_dim=16,
                     slot_mlp_hidden=32, transition_heads=2, transition_mlp=32,
                     decoder_hidden=32, decoder_layers=4, decoder_initial_norm=True,
                     image_decoder_channels=8, image_decoder_mult=(1, 1, 2),
                     image_decoder_attention=True, feature_loss_weight=1.0)
    model = SlotModel(cfg)
    assert model.grid == (4, 4)
    frames = torch.randint(0, 256, (1, 2, 3, 16, 16), dtype=torch.uint8)
    out = model(frames)
    assert {"image_loss", "feature_loss", "loss"} <= set(out)
    # the target is the backbone's last block output without the final LayerNorm, CLS dropped
    backbone = load_dinov2(folder).eval()
    x = preprocess(cfg, frames[:, 0])
    x = (x - torch.tensor(model.encoder.MEAN).view(1, 3, 1, 1)) / \
        torch.tensor(model.encoder.STD).view(1, 3, 1, 1)
    ref = backbone(pixel_values=x, output_hidden_states=True).hidden_states[-1][:, 1:]
    assert torch.allclose(model.features(frames[:, 0]), ref, atol=1e-5)
    out["loss"].backward()
    assert all(p.grad is None for p in model.encoder.backbone.parameters())
    assert model.slot_attention.q.weight.grad is not None
    with pytest.raises(FileNotFoundError, match="nothing is downloaded"):
        load_dinov2(tmp_path / "nowhere")
    # a checkpoint stores the trainable parts only; the backbone comes from its own folder
    save_model(tmp_path / "ckpt", model)
    from safetensors.torch import load_file

    assert not any(k.startswith("encoder.backbone") for k in
                   load_file(str(tmp_path / "ckpt" / "model.safetensors")))
    loaded = load_model(tmp_path / "ckpt")
    gen = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    assert torch.allclose(loaded.encode(frames, gen()), model.encode(frames, gen()), atol=1e-6)


def test_same_seed_same_model(tiny_slots):
    torch.manual_seed(3)
    a = SlotModel(tiny_slots)
    torch.manual_seed(3)
    b = SlotModel(tiny_slots)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)
    assert np.isfinite(sum(float(p.detach().sum()) for p in a.parameters()))
