"""Shared fixtures for agent tests: a small real dataset of oracle episodes, and tiny configs."""

import pytest
import torch

from agents.slotdit.model import DiTConfig, SlotDiT
from agents.slotdit.text import make_text_encoder
from agents.slots.config import SlotConfig
from sandbox.dataset.generator import GenerateConfig, generate


@pytest.fixture(scope="session")
def lt_dataset(tmp_path_factory):
    """Six successful Block-4 block-to-block oracle episodes at 96x96, with masks; framed
    ``crop`` (not the default), so the agent tests see the framing travel to their envs."""
    root = tmp_path_factory.mktemp("data") / "lt"
    generate(GenerateConfig(task="lt-block4-b2b", out=root, episodes=6, image_size=(96, 96),
                            framing="crop", shard_attempts=3, progress=False))
    return root


@pytest.fixture
def tiny_slots(tiny_slot_config):
    """A slot model config small enough to train a few steps in a test."""
    torch.manual_seed(0)
    return tiny_slot_config


@pytest.fixture(scope="session")
def tiny_slot_config() -> SlotConfig:
    return SlotConfig(preset="tiny", crop=(0.12, 0.92, 0.0, 1.0), image_size=(16, 20),
                      cnn_channels=(8, 8), cnn_strides=(2, 1), feature_dim=8, num_slots=6,
                      slot_dim=16, slot_mlp_hidden=32, transition_heads=2, transition_mlp=32,
                      decoder_hidden=16, decoder_layers=3, image_decoder_channels=8,
                      image_decoder_mult=(1, 1), clip_length=3, batch_size=2, lr=3e-3,
                      warmup_steps=2, total_steps=6, mask_supervision=True)


@pytest.fixture
def stepping_clock(monkeypatch):
    """Makes ``agents.training_loop``'s ``time.monotonic`` a clock that moves 1 s each time it is
    read, so that ``max_minutes`` stops a trainer at a step the test can know: the deadline is
    set at read 0, each step reads it twice and each validation twice (``max_minutes=8 / 60``
    with ``val_every=2`` stops after step 3)."""
    from agents import training_loop

    clock = iter(range(10**6))
    monkeypatch.setattr(training_loop, "time",
                        type("Clock", (), {"monotonic": lambda: next(clock)}))


@pytest.fixture
def overfit_dit():
    """Trains a tiny SlotDiT (window 4) on one batch alone, the windows of frames 2-5 of the
    first 4 episodes of ``lat`` mapped by ``norm``, for 60 steps of ``term(x0_pred, x0, k,
    starts)`` (``starts``: the windows' first rows in ``lat``); returns the term's losses."""
    def run(lat, norm, diffusion, term) -> list[float]:
        text = make_text_encoder("minilm")
        torch.manual_seed(0)
        net = SlotDiT(DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4).with_(
            num_slots=lat.slots.shape[1], slot_dim=lat.slots.shape[2], text_dim=text.dim,
            text_tokens=text.max_tokens))
        starts = [int(lat.offsets[e]) + 2 for e in range(4)]
        x0 = norm.encode(torch.stack([lat.slots[s:s + 4] for s in starts]))
        tok, mask = text([lat.instructions[e] for e in range(4)])
        opt = torch.optim.Adam(net.parameters(), lr=3e-3)
        losses = []
        for _ in range(60):
            _, x0_pred, k = diffusion.loss_terms(net, x0, tok, mask, None,
                                                 torch.Generator().manual_seed(0))
            loss = term(x0_pred, x0, k, starts)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        return losses
    return run
