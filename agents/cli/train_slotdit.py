"""``train-slotdit``: train the SlotDiT predictor on cached latents.

The DiT, diffusion and training fields are flags of their own (``--dit.hidden 256``,
``--diffusion.context-prob 0.5``, ``--train.lr 1e-4``): overrides, so that a field left out
keeps the preset's value or, with ``--init``, the init checkpoint's (the DiT and diffusion
fields; the training fields start from their defaults either way)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from agents.checkpoint import CheckpointError, read_config
from agents.cli.common import OnDevice, Progress, Training, given, overrides_of, prepare
from agents.control.plan_quality import quick_plan_scores
from agents.idm.consistency import IDMConsistency
from agents.idm.train import load_idm
from agents.latents import Latents
from agents.readout.consistency import ReadoutConsistency
from agents.slotdit.diffusion import DiffusionConfig
from agents.slotdit.model import PRESETS, DiTConfig
from agents.slotdit.model import preset as dit_preset
from agents.slotdit.predictor import Predictor
from agents.slotdit.train import PlanScorer, TrainConfig, train_slotdit

# ``preset`` is --preset; the diffusion's window is the DiT's; steps, idm and readout are the
# top-level --steps, --idm and --readout
DiTOverrides = overrides_of(
    DiTConfig, exclude=("preset",),
    default=lambda n: ", ".join(f"{p} {getattr(c, n)}" for p, c in PRESETS.items())
    + "; with --init the init's")
DiffusionOverrides = overrides_of(
    DiffusionConfig, exclude=("window",),
    default=lambda n: f"{getattr(DiffusionConfig(), n)}; with --init the init's")
TrainOverrides = overrides_of(TrainConfig, exclude=("steps", "idm", "readout"),
                              default=lambda n: str(getattr(TrainConfig(), n)))


@dataclass(kw_only=True)
class Args(Training, Progress, OnDevice):
    """train the SlotDiT predictor on cached latents"""

    latents: list[str]
    """one or more latents files from encode-latents (one slot model), sampled together"""
    preset: str | None = None
    """cpu (default) or paper; with --init: the init's"""
    out: str
    """run folder: checkpoint, logs, pictures"""
    val_latents: str | None = None
    """validation latents (default: hold out 10%)"""
    slot_checkpoint: str | None = None
    """stage-1 model, to decode frames in validation"""
    idm: str | None = None
    """a frozen IDM checkpoint of the same latents: its actions on the denoised slots are held
    to the dataset's (weight: --train.idm-weight, default 0.1; not in SlotDiT)"""
    readout: str | None = None
    """a frozen object-state readout of the same slot model: its positions in the denoised
    slots are held to those in the true ones (weight: --train.readout-weight, default 0.001
    per cm^2; not in SlotDiT)"""
    plan_idm: str | None = None
    """an IDM checkpoint of the same latents that scores the EMA model's plans at each
    validation, as eval-plans does (one plan per start, starts 9 frames apart): the plan
    actions' error over the mean action's on the first --plan-episodes training and
    validation episodes, logged as plan_train / plan_val in val.csv; not a loss term"""
    plan_episodes: int = 32
    """with --plan-idm: episodes of each set whose plans are scored"""
    init: str | None = None
    """fine-tune: start from this SlotDiT checkpoint's weights, architecture and diffusion
    settings (--dit.* and --diffusion.* override these)"""
    text_features: str | None = None
    """the text encoder's outputs from encode-text, for a machine where the encoder is not
    installed"""
    steps: int | None = None
    """training steps (default 4000)"""
    val_every: int = 500
    """validate every N steps"""
    ckpt_every: int = 500
    """write a checkpoint every N steps"""
    max_minutes: float | None = None
    """stop (with a checkpoint) after this long"""
    dit: DiTOverrides = field(default_factory=DiTOverrides)  # type: ignore[valid-type]
    """DiT fields to change from the preset's (or the init's)"""
    diffusion: DiffusionOverrides = field(  # type: ignore[valid-type]
        default_factory=DiffusionOverrides)
    """diffusion fields to change from the defaults (or the init's)"""
    train: TrainOverrides = field(default_factory=TrainOverrides)  # type: ignore[valid-type]
    """training fields to change from the defaults"""


def init_configs(init: str, preset: str | None, dit: dict[str, Any],
                 diffusion: dict[str, Any]) -> tuple[DiTConfig, DiffusionConfig]:
    """A fine-tune's DiT and diffusion configs: the init checkpoint's, with the flags'
    overrides (so a recipe such as ``context_prob`` carries over unless it is changed)."""
    try:
        meta = read_config(init, "slotdit")
    except CheckpointError as exc:
        raise SystemExit(str(exc)) from exc
    theirs = DiTConfig.from_dict(meta["config"])
    if preset is not None and preset != theirs.preset:
        raise SystemExit(f"--preset {preset!r}, but --init {init} is a {theirs.preset!r} "
                         f"SlotDiT; leave --preset out to fine-tune it")
    cfg = theirs.with_(**dit)
    return cfg, DiffusionConfig(**{**meta["diffusion"], "window": cfg.window, **diffusion})


def configs(args: Args) -> tuple[DiTConfig, DiffusionConfig, TrainConfig]:
    """The run's DiT, diffusion and training configs from the flags."""
    dit, diffusion, train = given(args.dit), given(args.diffusion), given(args.train)
    if args.steps:
        train["steps"] = args.steps
    if args.idm:
        train["idm"] = args.idm
    if args.readout:
        train["readout"] = args.readout
    try:
        if args.init:                     # the init's architecture and diffusion recipe
            cfg, dcfg = init_configs(args.init, args.preset, dit, diffusion)
        else:
            cfg = dit_preset(args.preset or "cpu", **dit)
            dcfg = DiffusionConfig(**{"window": cfg.window, **diffusion})
        tcfg = TrainConfig(**train)
    except (ValueError, TypeError) as exc:
        raise SystemExit(f"bad SlotDiT config: {exc}") from exc
    return cfg, dcfg, tcfg


def plan_scorer(idm_folder: str, episodes: int, seed: int) -> PlanScorer:
    """Scores of the plans of a training run's EMA predictor through the IDM in
    ``idm_folder``, on the first ``episodes`` training and validation episodes."""
    if episodes < 1:
        raise SystemExit(f"--plan-episodes must be at least 1, got {episodes}")
    try:
        idm = load_idm(idm_folder).eval()
    except CheckpointError as exc:
        raise SystemExit(f"--plan-idm: {exc}") from exc

    def score(pred: Predictor, train: Latents, val: Latents) -> dict[str, float]:
        return {f"plan_{name}": quick_plan_scores(pred, idm, lat, episodes, seed=seed)["plan"]
                for name, lat in (("train", train), ("val", val))}
    return score


def run(args: Args) -> int:
    device = prepare(args, "train-slotdit")
    cfg, dcfg, tcfg = configs(args)
    scorer = (plan_scorer(args.plan_idm, args.plan_episodes, tcfg.seed)
              if args.plan_idm else None)
    try:
        result = train_slotdit(args.latents, args.out, cfg, dcfg, tcfg, args.slot_checkpoint,
                               args.val_latents, args.val_every, args.ckpt_every,
                               progress=not args.no_progress, max_minutes=args.max_minutes,
                               init=args.init, device=device,
                               text_features=args.text_features,
                               auxiliary=[*IDMConsistency.from_config(tcfg),
                                          *ReadoutConsistency.from_config(tcfg)],
                               plan_scores=scorer)
    except CheckpointError as exc:         # a missing, corrupt or mismatched --init
        raise SystemExit(str(exc)) from exc
    except (ValueError, FileNotFoundError) as exc:  # bad latents, text features, --out
        raise SystemExit(f"train-slotdit: {exc}") from exc
    print(json.dumps(result, indent=2, default=str))
    return 0
