"""Slot-centric reference frames (``SlotConfig.reference_frames``, Invariant Slot Attention):
the properties measured on real tensors.

A small model with frames and the same model without (the standard one) are trained for a few
hundred steps on synthetic scenes, two of three coloured squares on a dark background, two-frame
clips in which the squares move by a few pixels, with mask supervision in the fixed order
colour v -> slot v (the ``cpu`` preset's warm-up order), which binds the slots in ~100 steps.
Then translating an image moves each square's slot frame by exactly the shift in grid units and
leaves the appearance part of the slot almost unchanged, while the standard model's slot changes;
the numbers are recorded in docs/invariant-slots.md. The default (frames off) is checked against
fingerprints of fixed-seed models computed at main (49e96e2) before the option existed.
"""

import hashlib

import numpy as np
import pytest
import torch

from agents.slots.config import PRESETS, SlotConfig, preset
from agents.slots.encode import encode_slots
from agents.slots.mask_loss import class_targets
from agents.slots.model import FRAME_DIMS, MAX_SCALE, MIN_SCALE, SlotModel, frame_grid, split_frames

H = W = 24                 # image size; the encoder grid is 12 x 12 (stride 2)
SIZE, MARGIN = 6, 4        # a square's side; its distance to the border before any shift
PALETTE = torch.tensor([[0.95, 0.25, 0.2], [0.2, 0.85, 0.3], [0.3, 0.4, 1.0]])
BACKGROUND = torch.tensor([0.15, 0.15, 0.18])
SHIFTS = [(2, 4), (-4, 2), (1, 3), (4, -4)]      # (dy, dx) pixels, odd ones off the grid cells
STEPS = 200


def render(corners: torch.Tensor, colours: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Squares with top-left ``corners`` (K, 2) in palette ``colours`` (K,) -> image (3, H, W)
    in [0, 1] and labels (H, W): colour v is label v + 1, the background 0."""
    img = BACKGROUND.view(3, 1, 1).repeat(1, H, W)
    lab = torch.zeros(H, W, dtype=torch.uint8)
    for (y, x), c in zip(corners.tolist(), colours.tolist()):
        img[:, y:y + SIZE, x:x + SIZE] = PALETTE[c].view(3, 1, 1)
        lab[y:y + SIZE, x:x + SIZE] = c + 1
    return img, lab


def scene(rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Two squares of different colours that neither touch nor leave the image when shifted
    by up to MARGIN pixels."""
    while True:
        c = rng.integers(MARGIN, H - SIZE - MARGIN + 1, size=(2, 2))
        if np.abs(c[0] - c[1]).max() >= SIZE + 1:
            return torch.as_tensor(c), torch.as_tensor(rng.choice(len(PALETTE), 2, replace=False))


def clips(scenes, shift=(0, 0), motion=((0, 0),), per_clip=None):
    """Clips (B, T, 3, H, W) and labels (B, T, H, W) of ``scenes`` translated by ``shift``,
    frame t moved further by ``motion[t]`` (or each clip by its own ``per_clip`` motions)."""
    frames, labels = [], []
    for i, (c, col) in enumerate(scenes):
        moves = motion if per_clip is None else per_clip[i]
        out = [render(c + torch.tensor(shift) + torch.tensor(m), col) for m in moves]
        frames.append(torch.stack([f for f, _ in out]))
        labels.append(torch.stack([lab for _, lab in out]))
    return torch.stack(frames), torch.stack(labels)


def squares_config(frames: bool) -> SlotConfig:
    return SlotConfig(preset="squares", image_size=(H, W), cnn_channels=(16, 16),
                      cnn_strides=(2, 1), feature_dim=16, num_slots=5, slot_dim=20,
                      slot_mlp_hidden=32, transition_heads=2, transition_mlp=32,
                      decoder_hidden=32, decoder_layers=3, image_decoder_channels=8,
                      image_decoder_mult=(1, 2), decoder_pos="relative", mask_supervision=True,
                      slot_init="per-slot", reference_frames=frames)


def train_on_squares(frames: bool) -> tuple[SlotModel, list[float]]:
    torch.manual_seed(0)
    model = SlotModel(squares_config(frames))
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    losses = []
    for step in range(STEPS):
        scenes = [scene(rng) for _ in range(8)]
        motion = [((0, 0), tuple(2 * rng.integers(-2, 3, size=2))) for _ in scenes]
        x, lab = clips(scenes, per_clip=motion)
        out = model(x, lab, torch.Generator().manual_seed(step), preprocessed=True,
                    order="label")
        opt.zero_grad()
        out["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        losses.append(float(out["loss"].detach()))
    return model.eval(), losses


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Ops this small run several times slower on 2 threads of a busy 2-core machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def trained() -> dict[bool, tuple[SlotModel, list[float]]]:
    """{reference_frames: (model trained on the squares, its losses)} for frames on and off."""
    return {frames: train_on_squares(frames) for frames in (True, False)}


def object_slots(model: SlotModel, x: torch.Tensor, lab: torch.Tensor, scenes
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each square's slot (B, T, 2, D): the slot whose last attention holds most of the square;
    with the share of the square it holds (B, T, 2) and the slot indices (B, T, 2)."""
    with torch.no_grad():
        slots, attns, _ = model.encode(x, torch.Generator().manual_seed(0), return_all=True,
                                       preprocessed=True)
    classes = [[int(v) + 1 for v in col] for _, col in scenes]
    target = class_targets(lab, model.grid, classes)[:, :, 1:]            # (B, T, 2, L)
    own = torch.einsum("btsl,btkl->btks", attns[-1], target)
    idx = own.argmax(-1)
    obj = torch.gather(slots, 2, idx[..., None].expand(-1, -1, -1, slots.shape[-1]))
    return obj, own.amax(-1) / target.sum(-1), idx


def translation_numbers(model: SlotModel, shift: tuple[int, int], n: int = 32
                        ) -> dict[str, float]:
    """One frame of ``n`` held-out scenes and the same scenes shifted by ``shift`` pixels:
    ``owned``, the mean share of a square its slot holds; ``appearance``, the mean change of a
    square's appearance (the whole slot without frames) over its mean norm; ``ratio``, that
    change over the mean distance between the appearances of squares of other colours; with
    frames ``pos_err_mean``/``pos_err_max``, |change of position - shift| in grid units."""
    scenes = [scene(np.random.default_rng([1, i])) for i in range(n)]
    (a, own_a, _), (b, own_b, _) = (object_slots(model, *clips(scenes, s), scenes)
                                    for s in ((0, 0), shift))
    a, b = a[:, 0], b[:, 0]
    frames = model.cfg.reference_frames
    app_a, app_b = (split_frames(a)[0], split_frames(b)[0]) if frames else (a, b)
    change = (app_b - app_a).norm(dim=-1).mean()
    colours = torch.stack([col for _, col in scenes]).reshape(-1)
    flat = app_a.reshape(-1, app_a.shape[-1])
    others = torch.cdist(flat, flat)[colours[:, None] != colours[None]].mean()
    out = {"owned": float(torch.cat([own_a, own_b]).mean()),
           "appearance": float(change / app_a.norm(dim=-1).mean()),
           "ratio": float(change / others)}
    if frames:
        grid_shift = torch.tensor([2 * shift[0] / H, 2 * shift[1] / W])
        err = (split_frames(b)[1][..., :2] - split_frames(a)[1][..., :2] - grid_shift).abs()
        out.update(pos_err_mean=float(err.mean()), pos_err_max=float(err.max()))
    return out


def test_translation_moves_the_frame_by_the_shift_and_keeps_the_appearance(trained):
    isa, standard = trained[True][0], trained[False][0]
    ratios = {True: [], False: []}
    for shift in SHIFTS:
        ours, theirs = translation_numbers(isa, shift), translation_numbers(standard, shift)
        print(shift, "isa", ours, "standard", theirs)
        assert ours["owned"] > 0.8 and theirs["owned"] > 0.8     # both bind the squares
        # measured 0.0016-0.0058 mean, 0.011-0.020 max: a pixel is 0.083 grid units here, the
        # shifts 0.08-0.33 per axis; an error under 0.6 px at worst still tells a 1 px shift (an
        # untrained model, whose slots bind nothing, is 0.24 off: its frames stay put)
        assert ours["pos_err_mean"] < 0.015 and ours["pos_err_max"] < 0.05, ours
        # measured 0.026-0.050 of the appearance's norm, 0.018-0.034 of the distance to squares
        # of another colour
        assert ours["appearance"] < 0.1 and ours["ratio"] < 0.08, ours
        ratios[True].append(ours["ratio"])
        ratios[False].append(theirs["ratio"])
    # the standard slot carries the position in its vector: it changes by 0.16-0.24 of the
    # distance to other squares (0.19-0.29 of its norm), 8x the frame model's appearance
    assert np.mean(ratios[False]) > 4 * np.mean(ratios[True]), ratios


def test_frames_follow_the_squares_through_a_clip(trained):
    """The transition carries each slot's frame to the next frame, where Slot Attention
    recomputes it: a square that moves keeps its slot and its frame moves with it; the whole
    clip translated moves every frame's positions by the shift and keeps the appearances."""
    model = trained[True][0]
    scenes = [scene(np.random.default_rng([2, i])) for i in range(32)]
    move = (2, -4)
    x, lab = clips(scenes, motion=((0, 0), move))
    slots, owned, idx = object_slots(model, x, lab, scenes)
    assert float(owned.mean()) > 0.8
    assert torch.equal(idx[:, 0], idx[:, 1])                      # each square keeps its slot
    pos = split_frames(slots)[1][..., :2]
    err = (pos[:, 1] - pos[:, 0] - torch.tensor([2 * move[0] / H, 2 * move[1] / W])).abs()
    assert float(err.mean()) < 0.015 and float(err.max()) < 0.05, err.max()   # 0.002, 0.014
    shifted, _, _ = object_slots(model, *clips(scenes, (-2, 2), ((0, 0), move)), scenes)
    err = (split_frames(shifted)[1][..., :2] - pos - torch.tensor([-4 / H, 4 / W])).abs()
    assert float(err.max()) < 0.05                                              # 0.018
    app, app_shifted = split_frames(slots)[0], split_frames(shifted)[0]
    change = (app_shifted - app).norm(dim=-1).mean() / app.norm(dim=-1).mean()
    assert float(change) < 0.1, change                                          # 0.017


def test_frames_lie_on_the_grid_scales_positive_near_the_squares(trained, tiny_slots):
    model = trained[True][0]
    scenes = [scene(np.random.default_rng([3, i])) for i in range(16)]
    x, lab = clips(scenes)
    slots, _, _ = object_slots(model, x, lab, scenes)
    pos, scale = split_frames(slots)[1].split(2, -1)
    ys = xs = (torch.arange(H) + 0.5) / H * 2 - 1
    centroid = torch.stack([torch.stack([(ys[:, None] * (lab[b, 0] == v + 1)).sum(),
                                         (xs[None] * (lab[b, 0] == v + 1)).sum()]) / SIZE ** 2
                            for b, (_, col) in enumerate(scenes) for v in col.tolist()])
    assert float((pos[:, 0].reshape(-1, 2) - centroid).abs().max()) < 0.05
    # a 6 px square is 0.5 grid units wide, a standard deviation of 0.144 over its pixels and
    # of 0.160 over the grid cells it touches when it starts on an odd pixel (measured
    # 0.135-0.18: the attention spills a little into the background)
    assert 0.11 < float(scale.min()) and float(scale.max()) < 0.2, scale
    # any slot, also of the trained model on noise and of an untrained model: inside the
    # grid (positions are weighted means of cell centres), scales positive and clamped
    g = torch.Generator().manual_seed(0)
    untrained = SlotModel(tiny_slots.with_(decoder_pos="relative", reference_frames=True))
    noise = torch.randint(0, 256, (2, 3, 3, 40, 48), generator=g, dtype=torch.uint8)
    with torch.no_grad():
        for net, out in ((model, model.encode(torch.rand(4, 3, 3, H, W, generator=g),
                                              preprocessed=True)),
                         (untrained, untrained.encode(noise))):
            pos, scale = split_frames(out)[1].split(2, -1)
            grid = frame_grid(*net.grid)
            assert pos.min() >= grid.min() - 1e-6 and pos.max() <= grid.max() + 1e-6
            assert scale.min() >= MIN_SCALE > 0 and scale.max() <= MAX_SCALE


def test_the_model_trains(trained, tiny_slots):
    losses = trained[True][1]
    assert np.mean(losses[-10:]) < 0.2 * np.mean(losses[:10]), losses[::20]
    # unsupervised, overfitting one clip of noise
    cfg = tiny_slots.with_(mask_supervision=False, decoder_pos="relative", reference_frames=True)
    model = SlotModel(cfg)
    frames = torch.randint(0, 256, (1, 3, 3, 40, 48), generator=torch.Generator().manual_seed(0),
                           dtype=torch.uint8)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = last = None
    for _ in range(60):
        out = model(frames, generator=torch.Generator().manual_seed(0))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        first = float(out["loss"].detach()) if first is None else first
        last = float(out["loss"].detach())
    assert last < 0.6 * first, (first, last)


def test_decoder_moves_masks_with_the_frames_and_stays_equivariant(tiny_slots):
    cfg = tiny_slots.with_(decoder_pos="relative", reference_frames=True)
    model = SlotModel(cfg).eval()
    h, w = model.grid
    slots = torch.randn(2, 1, cfg.num_slots, cfg.slot_dim)
    slots[..., -4:-2] = 0.3 * torch.rand(2, 1, cfg.num_slots, 2) - 0.15
    slots[..., -2:] = 0.1 + 0.3 * torch.rand(2, 1, cfg.num_slots, 2)
    _, masks, feats = model.decode(slots, return_features=True)
    moved = slots.clone()
    moved[..., -4:-2] += torch.tensor([2 / h, 4 / w])          # one cell down, two right
    _, masks_m, feats_m = model.decode(moved, return_features=True)
    assert torch.allclose(masks_m[..., 1:, 2:], masks[..., :-1, :-2], atol=1e-5)
    f, f_m = feats.unflatten(2, (h, w)), feats_m.unflatten(2, (h, w))
    assert torch.allclose(f_m[:, :, 1:, 2:], f[:, :, :-1, :-2], atol=1e-5)
    perm = torch.randperm(cfg.num_slots)
    _, masks_p = model.decode(slots[:, :, perm])
    _, masks_u = model.decode(slots)
    assert torch.allclose(masks_u[:, :, perm], masks_p, atol=1e-6)


def test_encode_frame_by_frame_equals_encode_and_slot_attention_is_equivariant(tiny_slots):
    cfg = tiny_slots.with_(decoder_pos="relative", reference_frames=True)
    model = SlotModel(cfg).eval()
    frames = torch.randint(0, 256, (2, 4, 3, 40, 48), generator=torch.Generator().manual_seed(1),
                           dtype=torch.uint8)
    clip, attns, _ = model.encode(frames, torch.Generator().manual_seed(7), return_all=True)
    assert clip.shape == (2, 4, cfg.num_slots, cfg.slot_dim)
    assert len(attns) == cfg.iters_first + 1            # one round more: the final frames
    gen, prev, steps = torch.Generator().manual_seed(7), None, []
    for t in range(frames.shape[1]):
        prev, _ = model.encode_step(frames[:, t], prev, generator=gen)
        steps.append(prev)
    assert torch.allclose(clip, torch.stack(steps, 1), atol=1e-6)
    x = model.project(model.features(frames[:, 0]))
    init = model.init(2, torch.Generator().manual_seed(0))
    assert init.shape[-1] == cfg.slot_dim and torch.all(init[..., -4:-2] == 0)
    perm = torch.randperm(cfg.num_slots)
    out, _ = model.slot_attention(x, init, 3)
    out_p, _ = model.slot_attention(x, init[:, perm], 3)
    assert torch.allclose(out[:, perm], out_p, atol=1e-5)
    assert torch.allclose(model.transition(init)[:, perm], model.transition(init[:, perm]),
                          atol=1e-5)


def test_encoded_latents_end_with_position_and_scale(lt_dataset, tiny_slots):
    model = SlotModel(tiny_slots.with_(decoder_pos="relative", reference_frames=True)).eval()
    lat = encode_slots(model, lt_dataset, "tiny", max_episodes=1, progress=False)
    assert lat.slots.shape[1:] == (tiny_slots.num_slots, tiny_slots.slot_dim)
    assert lat.spec["slot_frame"] == "position (y, x), scale (y, x)"
    pos, scale = lat.slots[..., -FRAME_DIMS:].split(2, -1)
    assert pos.abs().max() <= 1 and scale.min() >= MIN_SCALE
    plain = encode_slots(SlotModel(tiny_slots).eval(), lt_dataset, "tiny", max_episodes=1,
                         progress=False)
    assert "slot_frame" not in plain.spec


def test_the_preset_and_the_refused_combinations():
    cpu, isa = PRESETS["cpu"], preset("cpu-isa")
    assert isa == cpu.with_(preset="cpu-isa", reference_frames=True)
    assert not any(p.reference_frames for name, p in PRESETS.items() if name != "cpu-isa")
    model = SlotModel(isa)
    assert model.encoder.pos is None and model.init.mu.shape[-1] == isa.slot_dim - FRAME_DIMS
    with pytest.raises(ValueError, match="needs decoder_pos='relative', got 'learned'"):
        SlotConfig(reference_frames=True)
    with pytest.raises(ValueError, match="divisible by transition_heads"):
        cpu.with_(reference_frames=True, slot_dim=66)


# Fingerprints of checkpoint-free models (torch.manual_seed(0), then fixed-seed frames, initial
# noise and labels), computed at main 49e96e2 before reference_frames existed.
MAIN = {
    "tiny": ("6148a8e01ae4a9ec", 153.47374610023144, -20.498721048235893, 143.53534330427647,
             416.57543292449554, 26.908797235068, 1.552565336227417),
    "cpu": ("02bbb5ac00a4d3ad", 710.1381485595892, -10.803656680509448, 790.7986691650003,
            7579.301732276639, 372.94345528166104, 3.003593683242798),
    "cpu-cliport": ("e8592a2c0c6f1976", 707.4679858416422, -56.96089586801827, 1551.0994400214404,
                    11324.744893391136, 269.0124300741635, 3.4890482425689697),
    "cpu-unsupervised": ("8e3f639f13566a9d", 739.3779953395313, 13.897167919203639,
                         747.7972830403596, 9754.537147022646, 367.0178419530797,
                         0.198591947555542),
}


def fingerprint(cfg: SlotConfig) -> tuple:
    """(state-dict layout hash, parameter sum, slot sum, |slot| sum, reconstruction sum, sum
    of squared masks, training loss) of a fixed-seed model on fixed-seed frames."""
    torch.manual_seed(0)
    model = SlotModel(cfg).eval()
    keys = ";".join(f"{k}:{tuple(v.shape)}" for k, v in model.state_dict().items())
    g = torch.Generator().manual_seed(0)
    frames = torch.randint(0, 256, (1, 2, 3, 48, 60), generator=g, dtype=torch.uint8)
    with torch.no_grad():
        slots = model.encode(frames, generator=torch.Generator().manual_seed(1))
        recon, masks = model.decode(slots)
        labels = torch.randint(0, 4, (1, 2, 48, 60), generator=g).to(torch.uint8)
        loss = model(frames, labels if cfg.mask_supervision else None,
                     torch.Generator().manual_seed(2))["loss"]
    return (hashlib.sha256(keys.encode()).hexdigest()[:16],
            float(sum(p.detach().double().sum() for p in model.parameters())),
            float(slots.double().sum()), float(slots.double().abs().sum()),
            float(recon.double().sum()), float((masks.double() ** 2).sum()), float(loss))


@pytest.mark.parametrize("name", sorted(MAIN))
def test_with_frames_off_a_preset_model_is_the_one_at_main(name, tiny_slot_config):
    cfg = tiny_slot_config if name == "tiny" else PRESETS[name]
    assert not cfg.reference_frames
    keys, *numbers = fingerprint(cfg)
    assert keys == MAIN[name][0]
    assert numbers == pytest.approx(list(MAIN[name][1:]), rel=1e-5)
