"""The committed compact latents cache (``assets/latents/lt_block4_wide``) and the IDM shipped
on it (``idm_lt_block4_compact``): the files are the ones their manifest lists, the cache holds
the training set the issue asks for (>= 8,000 episodes) and the validation set, the IDM was
trained on exactly this map and reads the validation episodes' actions far better than the
mean action does, and a fresh clone trains the IDM and the DiT from the cache alone (no
generation, no encoding). Real committed files, real trained weights."""

from __future__ import annotations

import csv
import json

import pytest
import torch

from agents.checkpoint import SHIPPED, file_sha256, read_config
from agents.cli import main as agents_main
from agents.compact_map import CompactMap
from agents.idm.train import evaluate, load_idm
from agents.latents import Latents
from agents.slotdit.predictor import load_predictor

CACHE = SHIPPED.parent / "latents" / "lt_block4_wide"
IDM = SHIPPED / "idm_lt_block4_compact"


@pytest.fixture(scope="module")
def manifest() -> dict:
    return json.loads((CACHE / "manifest.json").read_text())


def test_the_cache_is_what_its_manifest_lists(manifest):
    for entry in manifest["files"].values():
        path = CACHE / entry["file"]
        assert path.stat().st_size == entry["bytes"]
        assert file_sha256(path) == entry["sha256"], f"{path} differs from its manifest"
    assert manifest["files"]["train"]["episodes"] >= 8000
    assert manifest["files"]["val"]["episodes"] >= 60
    assert "compact-latents" in manifest["command"]


def test_the_shipped_idm_was_trained_on_this_map_and_reads_the_val_actions(manifest):
    val = Latents.load(CACHE / manifest["files"]["val"]["file"])
    cmap = CompactMap.from_spec(val.spec["compact"])
    assert cmap.k == manifest["k"] and cmap.to_spec()["sha256"] == manifest["map_sha256"]
    spec = read_config(IDM, "idm")["latents"]
    assert spec["compact"]["sha256"] == manifest["map_sha256"]
    assert val.slots.shape[-1] == cmap.k
    idm = load_idm(IDM).eval()
    res = evaluate(idm, val, idm.action_mean)
    assert res["transitions"] > 800
    assert res["ratio"] < 0.1, res                       # measured: see the IDM's manifest


def test_a_fresh_clone_trains_the_idm_and_the_dit_from_the_cache_alone(manifest, tmp_path):
    train, val = (str(CACHE / manifest["files"][n]["file"]) for n in ("train", "val"))
    assert agents_main(["train-idm", "--latents", train, "--val-latents", val, "--out",
                        str(tmp_path / "idm"), "--steps", "3", "--val-every", "3",
                        "--threads", "1", "--no-progress"]) == 0
    assert agents_main(["train-slotdit", "--latents", train, "--val-latents", val,
                        "--plan-idm", str(IDM), "--plan-episodes", "2",
                        "--out", str(tmp_path / "dit"), "--steps", "2",
                        "--val-every", "2", "--dit.hidden", "32", "--dit.depth", "1",
                        "--dit.heads", "2", "--threads", "1", "--no-progress"]) == 0
    # the plans' error through the IDM is logged at each validation: the run's learning curve
    rows = list(csv.DictReader((tmp_path / "dit" / "val.csv").open()))
    assert [r["step"] for r in rows] == ["2"]
    assert all(0 < float(rows[0][f]) < 10 for f in ("plan_train", "plan_val"))
    pred = load_predictor(tmp_path / "dit")
    assert pred.spec["compact"]["sha256"] == manifest["map_sha256"]
    assert pred.net.cfg.slot_dim == manifest["k"]
    out = pred.rollout(torch.zeros(1, 1, manifest["slots"], manifest["k"]), 2,
                       ["push the red block to the blue block"])
    assert out.shape == (1, 2, manifest["slots"], manifest["k"]) and torch.isfinite(out).all()
