"""Latents (slots of a frozen slot model, privileged state slots) and SlotDiT training on a
real generated dataset: resume, EMA checkpoint, rollouts from the saved predictor."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from agents.latents import Latents
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import DiTConfig
from agents.slotdit.predictor import load_predictor
from agents.slotdit.train import TrainConfig, train_slotdit
from agents.slots.encode import encode_slots
from agents.slots.model import SlotModel
from agents.state_slots import state_slots
from sandbox.dataset.reader import SandboxDataset

TINY = DiTConfig(preset="tiny", hidden=32, depth=1, heads=2, window=4)
DIFF = DiffusionConfig(window=4, history=2)


def test_state_slots_hold_each_object_and_the_effector(lt_dataset, tmp_path):
    lat = state_slots(lt_dataset, progress=False)
    data = SandboxDataset(lt_dataset)
    assert lat.num_episodes == data.num_episodes == 6
    names = lat.spec["names"]
    assert names[-1] == "effector" and lat.slots.shape[1:] == (5, 4 + len(names))
    e0 = lat.slots[lat.episode(0)]
    objects = data.objects(0)
    states = data.object_states(0)
    i = names.index(objects[1])
    assert float(e0[0, 1, 4 + i]) == 1.0
    assert float(e0[3, 1, 0]) == pytest.approx((states[3, 1, 0] - 0.375) / 0.15, abs=1e-5)
    assert float(e0[3, 1, 2]) == pytest.approx(np.cos(states[3, 1, 3]), abs=1e-5)
    eff = data.table(0)["state"]
    assert float(e0[2, 4, 1]) == pytest.approx(eff[2][1] / 0.3, abs=1e-5)
    path = lat.save(tmp_path / "s.safetensors")
    back = Latents.load(path)
    assert torch.equal(back.slots, lat.slots) and back.instructions == lat.instructions
    assert back.spec["representation"] == "state"
    with pytest.raises(FileNotFoundError, match="encode-latents"):
        Latents.load(tmp_path / "none.safetensors")


def test_encoded_slots_match_the_slot_model_frame_by_frame(lt_dataset, tiny_slots):
    model = SlotModel(tiny_slots).eval()
    lat = encode_slots(model, lt_dataset, "tiny", seed=3, max_episodes=2, progress=False)
    assert lat.slots.shape[1:] == (tiny_slots.num_slots, tiny_slots.slot_dim)
    data = SandboxDataset(lt_dataset)
    frames = torch.from_numpy(data.frames(1).transpose(0, 3, 1, 2).copy())
    gen = torch.Generator().manual_seed(3 * 1_000_003 + 1)
    prev, ref = None, []
    for t in range(len(frames)):
        prev, _ = model.encode_step(frames[t:t + 1], prev, generator=gen)
        ref.append(prev[0])
    # the cache stores frames quantised to uint8 at the model size; the same up to rounding
    assert torch.allclose(lat.slots[lat.episode(1)], torch.stack(ref), atol=0.05)
    assert lat.spec["method"].startswith("mask-supervised")


def test_fresh_encoding_finds_each_frames_slots_from_the_initial_slots(lt_dataset, tiny_slots):
    model = SlotModel(tiny_slots).eval()
    with torch.no_grad():
        model.init.sigma.zero_()                     # no init noise: each frame's slots are fixed
    fresh = encode_slots(model, lt_dataset, "tiny", max_episodes=2, progress=False,
                         encoding="fresh")
    rec = encode_slots(model, lt_dataset, "tiny", max_episodes=2, progress=False)
    assert fresh.spec["encoding"] == "fresh" and rec.spec["encoding"] == "recurrent"
    data = SandboxDataset(lt_dataset)
    frames = torch.from_numpy(data.frames(1).transpose(0, 3, 1, 2).copy())
    with torch.no_grad():
        alone = torch.stack([model.encode_step(frames[t:t + 1])[0][0] for t in range(len(frames))])
    ep = fresh.episode(1)
    assert torch.allclose(fresh.slots[ep], alone, atol=0.05)   # no frame sees the one before
    assert torch.allclose(rec.slots[ep][0], alone[0], atol=0.05)  # frame 0: the same either way
    assert not torch.allclose(rec.slots[ep][1:], alone[1:], atol=0.05)
    with pytest.raises(ValueError, match="encoding must be one of recurrent, fresh"):
        encode_slots(model, lt_dataset, "tiny", progress=False, encoding="sideways")


def test_train_resume_and_rollout_from_the_checkpoint(lt_dataset, tmp_path):
    lat_path = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    out = tmp_path / "run"
    tcfg = TrainConfig(steps=4, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1)
    res = train_slotdit(lat_path, out, TINY, DIFF, tcfg, val_every=2, ckpt_every=2,
                        log_every=1, progress=False)
    assert res["step"] == 4
    assert np.isfinite(res["mse"]) and "mse_9" in res
    with open(out / "train.csv") as f:
        assert [int(r["step"]) for r in csv.DictReader(f)] == [1, 2, 3, 4]
    meta = json.loads((out / "config.json").read_text())
    assert meta["kind"] == "slotdit" and meta["latents"]["representation"] == "state"
    assert meta["text"]["kind"] == "minilm" and meta["steps"] == 4
    train_slotdit(lat_path, out, TINY, DIFF, TrainConfig(**{**tcfg.__dict__, "steps": 6}),
                  val_every=3, ckpt_every=3, log_every=1, progress=False)
    with open(out / "train.csv") as f:
        assert [int(r["step"]) for r in csv.DictReader(f)][-2:] == [5, 6]
    with pytest.raises(ValueError, match="another config"):
        train_slotdit(lat_path, out, TINY.with_(hidden=64), DIFF, tcfg, progress=False)
    with pytest.raises(ValueError, match="window"):
        train_slotdit(lat_path, tmp_path / "w", TINY, DiffusionConfig(), tcfg, progress=False)
    pred = load_predictor(out, sampling_steps=2)
    lat = Latents.load(lat_path)
    ctx = lat.slots[lat.episode(0)][None, :1]
    a = pred.rollout(ctx, 7, [lat.instructions[0]], generator=torch.Generator().manual_seed(0))
    b = pred.rollout(ctx, 7, [lat.instructions[0]], generator=torch.Generator().manual_seed(0))
    assert a.shape == (1, 7, *lat.slots.shape[1:]) and torch.equal(a, b)
    proc = subprocess.run([sys.executable, "-m", "agents", "train-slotdit", "--latents",
                           str(lat_path), "--out", str(tmp_path / "cli"), "--steps", "2",
                           "--dit.hidden", "32", "--dit.depth", "1", "--dit.heads", "2",
                           "--train.batch-size", "2", "--train.val-sampling-steps", "2",
                           "--dit.nonsense", "1", "--no-progress"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "--dit.nonsense" in proc.stderr


def test_training_on_several_latents_files_draws_windows_from_all(lt_dataset, tmp_path):
    """``--latents A B``: the episodes of both files train one SlotDiT (e.g. oracle episodes
    and episodes after a random prefix); files of different representations are refused."""
    full = state_slots(lt_dataset, progress=False)
    a = full.split([0, 1, 2]).save(tmp_path / "a.safetensors")
    b = full.split([3, 4, 5]).save(tmp_path / "b.safetensors")
    tcfg = TrainConfig(steps=2, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1)
    train_slotdit([a, b], tmp_path / "ab", TINY, DIFF, tcfg, val_latents=b, progress=False)
    train_slotdit(a, tmp_path / "a", TINY, DIFF, tcfg, val_latents=b, progress=False)
    both, alone = (json.loads((tmp_path / r / "config.json").read_text()) for r in ("ab", "a"))
    assert both["train_episodes"] == 6 and alone["train_episodes"] == 3
    assert both["windows"] > alone["windows"]
    assert both["latents_file"] == f"{a}, {b}"
    b_lat = Latents.load(b)
    b_lat.spec = {**b_lat.spec, "representation": "slots", "slot_checkpoint": "elsewhere"}
    other = b_lat.save(tmp_path / "slots.safetensors")   # same layout, another representation
    with pytest.raises(ValueError, match="different representations"):
        train_slotdit([a, other], tmp_path / "mixed", TINY, DIFF, tcfg, progress=False)


def test_fine_tuning_starts_from_the_init_checkpoint(lt_dataset, tmp_path):
    from safetensors.torch import load_file

    from agents.checkpoint import CheckpointError, weights_digest
    from agents.ship import ship

    lat_path = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    tcfg = TrainConfig(steps=3, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1)
    train_slotdit(lat_path, tmp_path / "a", TINY, DIFF, tcfg, progress=False)
    shipped = ship(tmp_path / "a", tmp_path / "shipped", ["(test)"], {})
    frozen = TrainConfig(**{**tcfg.__dict__, "lr": 0.0, "seed": 1})   # lr 0: nothing moves
    train_slotdit(lat_path, tmp_path / "b", TINY, DIFF, frozen, progress=False, init=shipped)
    train_slotdit(lat_path, tmp_path / "c", TINY, DIFF, frozen, progress=False)
    a, b, c = (load_file(str(tmp_path / r / "model.safetensors")) for r in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)       # a fresh start is another net
    meta_a, meta_b = (json.loads((tmp_path / r / "config.json").read_text()) for r in "ab")
    assert meta_b["latent_norm"] == meta_a["latent_norm"]
    assert meta_b["init"] == {"folder": str(shipped), "steps": 3,
                              "weights_sha256": weights_digest(shipped), "trained_steps": 3,
                              "training_wall_minutes": meta_b["init"]["training_wall_minutes"]}
    # shipped over its own init, the manifest counts the steps of both
    ship(tmp_path / "b", shipped, ["(test)"], {})
    manifest = json.loads((shipped / "manifest.json").read_text())
    assert manifest["trained_steps"] == 6
    assert manifest["fine_tuned_from"]["trained_steps"] == 3
    assert manifest["fine_tuned_from"]["fine_tune_steps"] == 3
    ship(tmp_path / "b", shipped, ["(test)"], {})       # again: the init is gone, still 6
    assert json.loads((shipped / "manifest.json").read_text())["trained_steps"] == 6
    train_slotdit(lat_path, tmp_path / "e", TINY, DIFF, frozen, progress=False,
                  init=tmp_path / "b")                          # from an unshipped run
    assert json.loads((tmp_path / "e" / "config.json").read_text())["init"]["trained_steps"] == 6
    from agents.curves import fine_tune_offset, plot_curves

    assert fine_tune_offset(tmp_path / "b", "step") == 3          # b's curve continues a's
    assert fine_tune_offset(tmp_path / "a", "step") == 0
    assert plot_curves({"a": tmp_path / "a", "b": tmp_path / "b"}, "mse", tmp_path / "c.png",
                       x="step").is_file()
    with pytest.raises(CheckpointError, match="hidden 32 there, 48 here"):
        train_slotdit(lat_path, tmp_path / "d", TINY.with_(hidden=48), DIFF, tcfg,
                      progress=False, init=tmp_path / "a")
    with pytest.raises(ValueError, match="started from"):      # resume keeps its init
        train_slotdit(lat_path, tmp_path / "b", TINY, DIFF, frozen, progress=False)


def test_a_fine_tune_may_grow_the_inits_depth_and_starts_where_the_init_was(lt_dataset,
                                                                           tmp_path):
    from agents.checkpoint import CheckpointError

    lat = state_slots(lt_dataset, progress=False)
    lat_path = lat.save(tmp_path / "state.safetensors")
    tcfg = TrainConfig(steps=3, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1)
    train_slotdit(lat_path, tmp_path / "a", TINY, DIFF, tcfg, progress=False)
    frozen = TrainConfig(**{**tcfg.__dict__, "lr": 0.0, "steps": 1})   # lr 0: nothing moves
    train_slotdit(lat_path, tmp_path / "b", TINY.with_(depth=3), DIFF, frozen, progress=False,
                  init=tmp_path / "a")
    a, b = load_predictor(tmp_path / "a"), load_predictor(tmp_path / "b")
    assert len(b.net.blocks) == 3
    meta = json.loads((tmp_path / "b" / "config.json").read_text())
    assert meta["config"]["depth"] == 3 and meta["init"]["trained_steps"] == 3
    context = lat.slots[None, :1]
    torch.manual_seed(5)
    ours = b.rollout(context, 3, [lat.instructions[0]])
    torch.manual_seed(5)
    theirs = a.rollout(context, 3, [lat.instructions[0]])
    assert torch.allclose(ours, theirs, atol=1e-4)            # the same plans, deeper
    with pytest.raises(CheckpointError, match="grow it only to a multiple of that, not 2"):
        train_slotdit(lat_path, tmp_path / "c", TINY.with_(depth=2), DIFF, frozen,
                      progress=False, init=tmp_path / "b")


def test_cli_fine_tune_keeps_the_inits_architecture_and_diffusion_recipe(lt_dataset, tmp_path):
    from agents.__main__ import main

    lat_path = state_slots(lt_dataset, progress=False).save(tmp_path / "state.safetensors")
    tcfg = TrainConfig(steps=2, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1)
    train_slotdit(lat_path, tmp_path / "a", TINY, DiffusionConfig(window=4, history=2,
                  context_prob=0.5, guidance_scale=2.0), tcfg, progress=False)
    common = ["train-slotdit", "--latents", str(lat_path), "--init", str(tmp_path / "a"),
              "--steps", "1", "--train.batch-size", "2", "--train.val-sampling-steps", "2",
              "--no-progress", "--no-malloc-tuning"]
    assert main([*common, "--out", str(tmp_path / "b")]) == 0
    meta = json.loads((tmp_path / "b" / "config.json").read_text())
    assert meta["config"]["hidden"] == 32 and meta["config"]["preset"] == "tiny"
    assert meta["diffusion"]["context_prob"] == 0.5 and meta["diffusion"]["history"] == 2
    assert meta["diffusion"]["guidance_scale"] == 2.0
    assert main([*common, "--out", str(tmp_path / "c"), "--diffusion.context-prob", "0.0"]) == 0
    assert json.loads((tmp_path / "c" / "config.json").read_text()
                      )["diffusion"]["context_prob"] == 0.0
    with pytest.raises(SystemExit, match="--preset 'cpu', but --init .* is a 'tiny' SlotDiT"):
        main([*common, "--out", str(tmp_path / "d"), "--preset", "cpu"])
    with pytest.raises(SystemExit, match="another architecture"):
        main([*common, "--out", str(tmp_path / "e"), "--dit.hidden", "48"])


def test_training_from_text_features_takes_the_encoders_steps_without_the_encoder(
        lt_dataset, tmp_path, monkeypatch):
    """``encode-text`` then ``train-slotdit --text-features``: the same losses as with the
    encoder, no encoder built, and a checkpoint that loads the encoder as usual."""
    from agents.__main__ import main
    from agents.slotdit import train as train_module

    lat = state_slots(lt_dataset, progress=False)
    lat_path = lat.save(tmp_path / "state.safetensors")
    feats = tmp_path / "text.safetensors"
    assert main(["encode-text", "--latents", str(lat_path), "--out", str(feats)]) == 0
    tcfg = TrainConfig(steps=3, batch_size=4, val_episodes=2, val_sampling_steps=2,
                       warmup_steps=1)
    train_slotdit(lat_path, tmp_path / "enc", TINY, DIFF, tcfg, log_every=1, progress=False)

    def no_encoder(*args, **kwargs):
        raise AssertionError("the text encoder was built")

    monkeypatch.setattr(train_module, "make_text_encoder", no_encoder)
    train_slotdit(lat_path, tmp_path / "feat", TINY, DIFF, tcfg, log_every=1, progress=False,
                  text_features=feats)
    monkeypatch.undo()
    losses = {r: [row["loss"] for row in csv.DictReader(open(tmp_path / r / "train.csv"))]
              for r in ("enc", "feat")}
    assert losses["feat"] == losses["enc"] and len(losses["enc"]) == 3
    meta = json.loads((tmp_path / "feat" / "config.json").read_text())
    assert meta["text"] == {"kind": "minilm", "max_tokens": 20}
    assert meta["text_features_file"] == str(feats)
    assert load_predictor(tmp_path / "feat").text.kind == "minilm"
    part = lat.split([0]).save(tmp_path / "one.safetensors")
    assert main(["encode-text", "--latents", str(part), "--out", str(tmp_path / "one.st")]) == 0
    with pytest.raises(SystemExit, match="train-slotdit: .* not in the text features"):
        main(["train-slotdit", "--latents", str(lat_path), "--out", str(tmp_path / "x"),
              "--text-features", str(tmp_path / "one.st"), "--steps", "1", "--no-progress",
              "--no-malloc-tuning", "--dit.hidden", "32", "--dit.depth", "1",
              "--dit.heads", "2"])
    with pytest.raises(ValueError, match="of a 'minilm' encoder; this run's text_encoder is 't5'"):
        train_slotdit(lat_path, tmp_path / "t5", TINY, DIFF, TrainConfig(
            **{**tcfg.__dict__, "text_encoder": "t5"}), progress=False, text_features=feats)
