"""SlotDiT: the diffusion maths (schedule, parameterisations, fused min-SNR, DDIM, guidance,
rollout) and the network (shapes, RoPE equivariance, adaLN-Zero, learning a tiny batch)."""

import math

import pytest
import torch

from agents.slotdit.diffusion import (Diffusion, DiffusionConfig, cosine_alphas_cumprod,
                                      fused_snr_weights)
from agents.slotdit.model import (DiTConfig, SlotDiT, apply_rope, deepen_state, preset,
                                  rope_angles)

TINY = DiTConfig(preset="tiny", slot_dim=6, num_slots=3, window=5, hidden=32, depth=2, heads=2,
                 text_dim=8, text_tokens=4)


def _text(b, cfg=TINY, seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.ones(b, cfg.text_tokens, dtype=torch.bool)
    mask[:, -1] = False
    return torch.randn(b, cfg.text_tokens, cfg.text_dim, generator=g), mask


def test_cosine_schedule_matches_the_reference_values():
    ab = cosine_alphas_cumprod(1000, 1e-4)
    assert ab[0] == pytest.approx(0.99999, abs=2e-5)
    assert ab[999] < 1e-30
    snr = ab / (1 - ab)
    assert int(torch.nonzero(snr < 5)[0]) == 267            # first k with SNR < 5 (SlotDiT)
    ab_dfot = cosine_alphas_cumprod(1000, 0.008)
    assert int(torch.nonzero(ab_dfot / (1 - ab_dfot) < 5)[0]) == 261
    assert float(ab_dfot[499]) == pytest.approx(0.494, abs=2e-3)
    assert torch.all(ab[1:] < ab[:-1])
    levels = Diffusion().ddim_levels
    assert levels[:3].tolist() == [-1, 19, 39] and levels[-2:].tolist() == [979, 999]


def test_fused_min_snr_weights_reduce_to_min_snr_without_neighbours():
    snr = torch.tensor([[0.01, 0.5, 4.9, 5.0, 12.0, 1e4]])
    expected = snr.clamp(max=5) / (snr + 1)
    assert torch.allclose(fused_snr_weights(snr, 5.0, 0.0), expected, rtol=1e-4)
    for value in snr[0]:          # a single frame has no neighbours whatever the decay
        one = value.view(1, 1)
        assert torch.allclose(fused_snr_weights(one, 5.0, 0.9), one.clamp(max=5) / (one + 1),
                              rtol=1e-4)
    # a pure-noise frame next to clean frames keeps a positive weight
    w = fused_snr_weights(torch.tensor([[1e4, 0.0, 1e4]]), 5.0, 0.9)
    assert w[0, 1] > 0
    cum = 0.5 * (1.0 + 1.0)       # exclusive EMA of the neighbours' normalised clipped SNR
    assert float(w[0, 1]) == pytest.approx(5 * 0.9 * cum / (5 * 0.9 * cum + 1), rel=1e-5)


def test_v_x0_eps_conversions_invert():
    d = Diffusion()
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(2, 5, 3, 6, generator=g)
    eps = torch.randn(2, 5, 3, 6, generator=g)
    k = torch.tensor([[0, 10, 267, 500, 998], [999, 1, 300, 700, 50]])
    xk = d.q_sample(x0, k, eps)
    v = d.v_target(x0, k, eps)
    assert torch.allclose(d.x0_from_v(xk, k, v), x0, atol=1e-5)
    assert torch.allclose(d.eps_from_v(xk, k, v), eps, atol=1e-5)
    last = torch.full_like(k, 999)
    assert torch.allclose(d.x0_from_v(xk, last, v), -v, atol=1e-6)


def _oracle(d: Diffusion, x0: torch.Tensor):
    """A 'model' that returns the true v for clean slots x0 (wherever x is)."""
    def model(x, k, text, mask, null):
        ab = d._ab(k, x)
        return (ab.sqrt() * x - x0.repeat_interleave(x.shape[0] // x0.shape[0], 0)) / \
            (1 - ab).clamp(min=1e-20).sqrt()
    return model


def test_ddim_with_an_oracle_model_recovers_the_clean_slots_and_keeps_the_context():
    d = Diffusion(DiffusionConfig(window=5, history=2))
    g = torch.Generator().manual_seed(1)
    x0 = torch.randn(2, 5, 3, 6, generator=g)
    text, mask = _text(2)
    context = torch.tensor([[True, False, False, False, False]] * 2)
    x = torch.where(context[..., None, None], x0, torch.zeros_like(x0))
    out = d.sample(_oracle(d, x0), x, context, text, mask, guidance_scale=1.0, generator=g)
    assert torch.allclose(out, x0, atol=1e-4)
    assert torch.equal(out[:, 0], x0[:, 0])               # context frames are not touched
    guided = d.sample(_oracle(d, x0), x, context, text, mask, guidance_scale=1.5, generator=g)
    assert torch.equal(guided[:, 0], x0[:, 0])
    assert torch.allclose(guided, x0, atol=1e-4)          # both branches agree with an oracle


def test_the_pyramid_schedule_lags_each_new_frame_one_step_behind_the_one_before():
    """Diffusion Forcing's pyramid: new frame j waits at pure noise for j model calls, every
    call sees the earlier frames at no higher a level, and an oracle model still recovers the
    clean slots; with one new frame it is the full schedule."""
    cfg = DiffusionConfig(window=5, history=2, sampling_steps=4, schedule="pyramid")
    d = Diffusion(cfg)
    g = torch.Generator().manual_seed(1)
    x0 = torch.randn(2, 5, 3, 6, generator=g)
    text, mask = _text(2)
    context = torch.tensor([[True, False, False, False, False],
                            [True, True, False, False, False]])
    seen = []
    oracle = _oracle(d, x0)

    def spy(x, k, *rest):
        seen.append(k.clone())
        return oracle(x, k, *rest)

    x = torch.where(context[..., None, None], x0, torch.zeros_like(x0))
    out = d.sample(spy, x, context, text, mask, guidance_scale=1.0, generator=g)
    assert torch.allclose(out, x0, atol=1e-4)
    assert torch.equal(out[0, :1], x[0, :1]) and torch.equal(out[1, :2], x[1, :2])
    assert len(seen) == 4 + 3                       # sampling_steps + 4 new frames - 1
    levels = torch.stack(seen)                      # (calls, B, T)
    first = levels[:, 0, 1:]                        # sample 0: new frames 1..4
    assert torch.all(first[:, :-1] <= first[:, 1:])
    top = cfg.steps - 1
    for j in range(4):
        assert torch.all(first[:j, j] == top) and first[j, j] == top and first[j + 1, j] < top
    full = Diffusion(DiffusionConfig(window=2, history=1, sampling_steps=4))
    pyr = Diffusion(DiffusionConfig(window=2, history=1, sampling_steps=4, schedule="pyramid"))
    one = torch.tensor([[True, False]])
    assert torch.equal(full.schedule_rows(one), pyr.schedule_rows(one))
    with pytest.raises(ValueError, match="schedule must be one of full, pyramid"):
        DiffusionConfig(schedule="causal")


def test_context_frames_are_unchanged_by_sampling_a_real_network():
    torch.manual_seed(0)
    net = SlotDiT(TINY).eval()
    d = Diffusion(DiffusionConfig(window=5, history=2, sampling_steps=5))
    x = torch.randn(2, 5, 3, 6)
    context = torch.tensor([[True, True, False, False, False], [True, False, False, False, False]])
    text, mask = _text(2)
    out = d.sample(net, x, context, text, mask, generator=torch.Generator().manual_seed(0))
    assert torch.equal(out[0, :2], x[0, :2]) and torch.equal(out[1, :1], x[1, :1])
    assert not torch.allclose(out[0, 2:], x[0, 2:])


def test_guidance_scale_one_equals_the_conditional_branch():
    torch.manual_seed(0)
    net = SlotDiT(TINY).eval()
    d = Diffusion(DiffusionConfig(window=5, history=2, sampling_steps=4))
    x = torch.randn(1, 5, 3, 6)
    context = torch.tensor([[True, False, False, False, False]])
    text, mask = _text(1)

    cond = d.sample(net, x, context, text, mask, guidance_scale=1.0,
                    generator=torch.Generator().manual_seed(3))
    # scale 1 skips the unconditional branch; a scale a hair above 1 runs both branches in one
    # interleaved batch and must give the conditional result (w x_c - (w - 1) x_u -> x_c)
    d_guided = Diffusion(DiffusionConfig(window=5, history=2, sampling_steps=4,
                                         guidance_scale=1.5))
    both = d_guided.sample(net, x, context, text, mask, guidance_scale=1.0 + 1e-9,
                           generator=torch.Generator().manual_seed(3))
    assert torch.allclose(cond, both, atol=1e-5)
    guided = d_guided.sample(net, x, context, text, mask,
                             generator=torch.Generator().manual_seed(3))
    assert not torch.allclose(cond, guided, atol=1e-4)


def test_text_guidance_keeps_the_history_and_drops_only_the_caption():
    torch.manual_seed(0)
    net = SlotDiT(TINY).eval()
    with torch.no_grad():                  # off adaLN-Zero's init, where tokens do not interact
        for w in net.parameters():
            w.add_(0.1 * torch.randn_like(w))
    x = torch.randn(1, 5, 3, 6)
    context = torch.tensor([[True, False, False, False, False]])
    text, mask = _text(1)

    def run(model, guidance, w=3.0):
        d = Diffusion(DiffusionConfig(window=5, history=2, sampling_steps=4, guidance=guidance))
        return d.sample(model, x, context, text, mask, guidance_scale=w,
                        generator=torch.Generator().manual_seed(3))

    def deaf(x, k, text, mask, null):              # the same net, blind to the caption
        return net(x, k, text, mask, torch.ones(x.shape[0], dtype=torch.bool))

    plain = Diffusion(DiffusionConfig(window=5, history=2, sampling_steps=4)).sample(
        deaf, x, context, text, mask, guidance_scale=1.0, generator=torch.Generator().manual_seed(3))
    # a caption-blind model: text guidance has nothing to amplify, history guidance has
    assert torch.allclose(run(deaf, "text"), plain, atol=1e-5)
    assert not torch.allclose(run(deaf, "history+text"), plain, atol=1e-4)
    # with the caption heard, the two guidances differ, and both keep the context frame
    a, b = run(net, "text"), run(net, "history+text")
    assert not torch.allclose(a, b, atol=1e-4)
    assert torch.equal(a[:, 0], x[:, 0]) and torch.equal(b[:, 0], x[:, 0])
    with pytest.raises(ValueError, match="guidance must be one of history\\+text, text"):
        DiffusionConfig(guidance="both")


def test_rollout_shapes_windows_and_history():
    d = Diffusion(DiffusionConfig(window=5, history=2, sampling_steps=3))
    calls = []

    def model(x, k, text, mask, null):
        calls.append(x.shape[1])
        return torch.zeros_like(x)

    ctx = torch.randn(2, 1, 3, 6)
    text, mask = _text(2)
    out = d.rollout(model, ctx, 11, text, mask, guidance_scale=1.0)
    assert out.shape == (2, 11, 3, 6)
    # windows: 1 context + 4 new, then 2 history + 3 new, twice -> 4 + 3 + 3 = 10 < 11 -> 4 windows
    assert len(calls) == 4 * 3 and set(calls) == {5}
    with pytest.raises(ValueError, match="context must have"):
        d.rollout(model, torch.randn(2, 5, 3, 6), 3, text, mask)


def test_network_shapes_and_adaln_zero_start():
    torch.manual_seed(0)
    net = SlotDiT(TINY)
    x = torch.randn(2, 5, 3, 6)
    k = torch.randint(0, 1000, (2, 5))
    text, mask = _text(2)
    v = net(x, k, text, mask)
    assert v.shape == x.shape
    # adaLN-Zero: self-attention and MLP start gated off; only the text cross-attention (its
    # adaLN is not zeroed, as in SlotDiT) changes the tokens at initialisation
    h = net.embed(x).reshape(2, 15, -1)
    e = net.noise_embed(k)
    y = net.caption(text)
    block = net.blocks[0]
    assert torch.count_nonzero(block.ada(e)) == 0
    out = block(h, e, y, mask, net.rope(5, 3, x.device), 3)
    bc, sc, gc = block.ada_cross(e).repeat_interleave(3, 1).chunk(3, -1)
    cross = gc * block.cross(block.norm_q(h) * (1 + sc) + bc, block.norm_kv(y), mask)
    assert torch.allclose(out, h + cross, atol=1e-6)
    with pytest.raises(ValueError, match="dimension"):
        net(torch.randn(2, 5, 3, 7), k, text, mask)
    assert preset("paper").hidden == 512 and preset("paper").depth == 8
    assert preset("paper").heads == 8 and preset("paper").window == 10
    with pytest.raises(ValueError, match="valid: cpu, paper"):
        preset("xl")


def _trained_like(cfg):
    torch.manual_seed(0)
    net = SlotDiT(cfg).eval()
    for block in net.blocks:                 # give the zero-initialised gates some weight
        torch.nn.init.normal_(block.ada[-1].weight, std=0.2)
    return net


def test_a_deepened_network_computes_what_the_shallow_one_did_and_then_trains_its_new_blocks():
    shallow = _trained_like(TINY)
    for block in shallow.blocks:                       # open the cross gates as training would
        torch.nn.init.normal_(block.ada_cross[-1].weight, std=0.2)
    deep = SlotDiT(TINY.with_(depth=6)).eval()
    deep.load_state_dict(deepen_state(shallow.state_dict(), 2, 6))
    x, k = torch.randn(2, 5, 3, 6), torch.randint(0, 1000, (2, 5))
    text, mask = _text(2)
    with torch.no_grad():
        assert torch.allclose(deep(x, k, text, mask), shallow(x, k, text, mask), atol=1e-5)
    # blocks 0, 3 carry blocks 0, 1; their copies are the same weights with closed gates
    for src, dst in [(0, 1), (0, 2), (1, 4), (1, 5)]:
        mine, theirs = deep.blocks[dst], shallow.blocks[src]
        assert torch.equal(mine.attn.qkv.weight, theirs.attn.qkv.weight)
        assert torch.count_nonzero(mine.ada[-1].weight) == 0
        assert torch.count_nonzero(mine.ada_cross[-1].bias) == 0
    assert torch.equal(deep.blocks[3].ada[-1].weight, shallow.blocks[1].ada[-1].weight)
    # the closed gates still get gradients, so the new blocks can open (adaLN-Zero)
    deep.train()
    v = deep(x, k, text, mask)
    v.square().mean().backward()
    assert deep.blocks[1].ada[-1].weight.grad.abs().sum() > 0
    assert deep.blocks[1].attn.qkv.weight.grad.abs().sum() == 0       # gated off for now
    with pytest.raises(ValueError, match="only to a multiple of it, not 5"):
        deepen_state(shallow.state_dict(), 2, 5)


def test_temporal_rope_is_equivariant_to_permuting_slots_within_frames():
    net = _trained_like(TINY)
    x = torch.randn(2, 5, 3, 6)
    k = torch.randint(0, 1000, (2, 5))
    text, mask = _text(2)
    perm = torch.tensor([2, 0, 1])
    v = net(x, k, text, mask)
    v_p = net(x[:, :, perm], k, text, mask)
    assert torch.allclose(v[:, :, perm], v_p, atol=1e-5)
    slot_rope = _trained_like(TINY.with_(rope="temporal+slot"))
    w = slot_rope(x, k, text, mask)
    w_p = slot_rope(x[:, :, perm], k, text, mask)
    assert not torch.allclose(w[:, :, perm], w_p, atol=1e-3)
    # frames are ordered: permuting frames is not an equivariance
    fperm = torch.tensor([1, 0, 2, 3, 4])
    assert not torch.allclose(net(x[:, fperm], k[:, fperm], text, mask)[:, fperm], v, atol=1e-3)


def test_rope_rotates_interleaved_pairs_and_keeps_norms():
    angles = rope_angles(torch.arange(4), 8, 10000.0)
    assert angles.shape == (4, 4)
    assert float(angles[1, 0]) == pytest.approx(1.0) and float(angles[1, 1]) == \
        pytest.approx(10000 ** (-2 / 8))
    x = torch.randn(4, 8)
    y = apply_rope(x, angles)
    assert torch.allclose(y.norm(dim=-1), x.norm(dim=-1), atol=1e-5)
    assert torch.allclose(y[0], x[0])
    # pair (0, 1) at position 1 is rotated by 1 rad
    c, s = math.cos(1.0), math.sin(1.0)
    assert float(y[1, 0]) == pytest.approx(float(x[1, 0] * c - x[1, 1] * s), abs=1e-5)


def test_overfitting_one_tiny_batch_drives_the_loss_down():
    torch.manual_seed(0)
    net = SlotDiT(TINY)
    d = Diffusion(DiffusionConfig(window=5, history=2))
    x0 = torch.randn(4, 5, 3, 6)
    text, mask = _text(4)
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    losses = []
    for step in range(150):
        loss = d.loss(net, x0, text, mask, generator=torch.Generator().manual_seed(step % 4))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert sum(losses[-10:]) / 10 < 0.5 * sum(losses[:10]) / 10, (losses[:3], losses[-3:])


def test_null_caption_replaces_text_only_where_asked():
    net = _trained_like(TINY)
    x = torch.randn(2, 5, 3, 6)
    k = torch.randint(0, 1000, (2, 5))
    text, mask = _text(2)
    other, _ = _text(2, seed=5)
    none = torch.tensor([False, False])
    both = torch.tensor([True, True])
    assert torch.allclose(net(x, k, text, mask, none), net(x, k, text, mask))
    assert torch.allclose(net(x, k, text, mask, both), net(x, k, other, mask, both))
    assert not torch.allclose(net(x, k, text, mask), net(x, k, other, mask), atol=1e-4)


def _training_levels(cfg: DiffusionConfig, generator: torch.Generator) -> torch.Tensor:
    """The (sample, frame) noise levels one training loss draws for 64 windows of 5 frames."""
    seen = []

    def model(x, k, text, mask, null):
        seen.append(k.clone())
        return torch.zeros_like(x)

    text, mask = _text(64)
    Diffusion(cfg).loss(model, torch.randn(64, 5, 3, 6), text, mask, generator=generator)
    return seen[-1]


def test_context_prob_trains_on_clean_history_frames():
    k = _training_levels(DiffusionConfig(window=5, history=2, context_prob=1.0),
                         torch.Generator().manual_seed(0))
    assert torch.all(k[:, 0] == 0)                         # every sample has a clean frame 0
    two = (k[:, 1] == 0).float().mean()
    assert 0.3 < float(two) < 0.7                          # half of them 'history' = 2 frames
    k = _training_levels(DiffusionConfig(window=5, history=2), torch.Generator().manual_seed(0))
    assert float((k[:, 0] == 0).float().mean()) < 0.05     # SlotDiT: all independent
    with pytest.raises(ValueError, match="context_prob"):
        DiffusionConfig(context_prob=2.0)


def test_shared_level_prob_gives_every_frame_of_a_sample_one_level():
    gen = torch.Generator().manual_seed(0)
    k = _training_levels(DiffusionConfig(window=5, history=2, shared_level_prob=1.0), gen)
    assert torch.all(k == k[:, :1]) and k[:, 0].unique().numel() > 10   # one level a sample
    k = _training_levels(DiffusionConfig(window=5, history=2, shared_level_prob=0.5,
                                         context_prob=1.0), gen)
    assert torch.all(k[:, 0] == 0)                         # clean history stays clean
    shared = (k[:, 2:] == k[:, 2:3]).all(1).float().mean()  # the frames after the history
    assert 0.3 < float(shared) < 0.7
    with pytest.raises(ValueError, match="shared_level_prob"):
        DiffusionConfig(shared_level_prob=-0.1)
