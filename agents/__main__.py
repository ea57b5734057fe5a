"""Training and scoring commands: ``python -m agents {train-slots,eval-slots,encode-latents,
encode-text,train-slotdit,imagine-latents,train-idm,train-readout,eval-plans,ship,
plot-curves,plot-success} ...``.

Training commands set glibc's malloc to keep freed memory (``MALLOC_MMAP_MAX_=0``,
``MALLOC_TRIM_THRESHOLD_``, ``MALLOC_TOP_PAD_``), which more than halves CPU step times of
PyTorch training here; glibc reads them at start-up, so the command re-executes itself once
with them set (``--no-malloc-tuning`` keeps the environment as it is).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

MALLOC_ENV = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": "100000000000",
              "MALLOC_TOP_PAD_": "1000000000"}
TRAINING = ("train-slots", "train-slotdit", "encode-latents", "imagine-latents", "train-idm",
            "train-readout")
# the commands whose networks may run on a GPU (``--device``; agents.device)
ON_DEVICE = ("train-slots", "encode-latents", "train-slotdit", "train-idm", "imagine-latents",
             "eval-plans")


def _tune_malloc(argv: list[str]) -> None:
    if "--no-malloc-tuning" in argv or all(os.environ.get(k) == v for k, v in MALLOC_ENV.items()):
        return
    env = {**os.environ, **MALLOC_ENV}
    os.execve(sys.executable, [sys.executable, "-m", "agents", *argv], env)


def _init_configs(init: str, preset: str | None, dit: dict, diffusion: dict):
    """A fine-tune's DiT and diffusion configs: the init checkpoint's, with ``--set``'s
    overrides (so a recipe such as ``context_prob`` carries over unless it is changed)."""
    from agents.checkpoint import CheckpointError, read_config
    from agents.slotdit.diffusion import DiffusionConfig
    from agents.slotdit.model import DiTConfig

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


def _overrides(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise SystemExit(f"--set takes KEY=VALUE (a JSON value), got {pair!r}")
        key, value = pair.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    return out


def _run_options(p: argparse.ArgumentParser, progress: bool = True) -> None:
    """The options the compute commands share: torch threads, a switch for the progress bar
    (``progress``), for the training commands one for the allocator tuning and, where the
    networks may run on a GPU, ``--device``."""
    p.add_argument("--threads", type=int, help="torch threads (default: all cores)")
    if p.prog.split()[-1] in ON_DEVICE:
        p.add_argument("--device", default="auto",
                       help="auto (a CUDA GPU if torch sees one, else the CPU), cpu, cuda or "
                            "cuda:N")
    if progress:
        p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    if p.prog.split()[-1] in TRAINING:            # the sub-command's name
        p.add_argument("--no-malloc-tuning", action="store_true",
                       help="do not re-execute with glibc's malloc tuned (MALLOC_* variables)")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in TRAINING:
        _tune_malloc(argv)
    parser = argparse.ArgumentParser(prog="python -m agents", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train-slots", help="train the stage-1 slot model (resumable)")
    p.add_argument("--data", required=True, help="training dataset folder (sandbox generate)")
    p.add_argument("--val-data", help="validation dataset (default: hold out 10%% of --data)")
    p.add_argument("--preset", default="cpu", help="cpu, cpu-wide, cpu-cliport, cpu-unsupervised, paper, paper-cliport")
    p.add_argument("--out", required=True, help="run folder: checkpoint, logs, pictures")
    p.add_argument("--steps", type=int, help="total steps (default: the preset's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field (JSON value), e.g. --set num_slots=8")
    p.add_argument("--val-every", type=int, default=250)
    p.add_argument("--ckpt-every", type=int, default=250)
    p.add_argument("--max-episodes", type=int, help="use only the first N episodes")
    p.add_argument("--max-minutes", type=float, help="stop (with a checkpoint) after this long")
    _run_options(p)

    p = sub.add_parser("eval-slots", help="score a slot checkpoint against ground-truth masks")
    p.add_argument("checkpoint")
    p.add_argument("--data", required=True, help="dataset folder with masks")
    p.add_argument("--clip-length", type=int, help="frames per clip (default: the config's)")
    p.add_argument("--clips", type=int, default=200, help="clips to score (spread evenly)")
    p.add_argument("--json", help="also write the scores here")
    p.add_argument("--picture", help="write a slot-mask picture of the first clip here")
    _run_options(p, progress=False)
    p = sub.add_parser("encode-latents",
                       help="cache per-frame latents of a dataset: slots of a frozen slot "
                            "model, or privileged state slots")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--out", required=True, help="latents file (.safetensors)")
    p.add_argument("--slots", help="slot model checkpoint (omit with --state)")
    p.add_argument("--state", action="store_true", help="state slots instead of a slot model")
    p.add_argument("--names-from", help="state latents whose object-name order (LanguageTable) "
                                        "or slot count (CLIPort) to reuse, e.g. for validation "
                                        "state slots")
    p.add_argument("--encoding", choices=("recurrent", "fresh"), default="recurrent",
                   help="slots of each frame from the previous frame's (the slot model's "
                        "transition) or afresh from the initial slots; an agent observes as its "
                        "checkpoints' latents were encoded")
    p.add_argument("--frame-stride", type=int, default=1,
                   help="keep every K-th frame of each episode (and its last), e.g. for a "
                        "CLIPort predictor; the IDM's latents keep every frame")
    p.add_argument("--rest-frames", type=int, default=0,
                   help="append N copies of each episode's last (settled) frame, after the "
                        "stride, so that every episode gives training windows, also from its "
                        "last pick-and-place (CLIPort's predictor); the IDM's latents keep none")
    p.add_argument("--max-episodes", type=int)
    p.add_argument("--seed", type=int, default=0)
    _run_options(p, progress=False)

    p = sub.add_parser("encode-text",
                       help="cache a frozen text encoder's outputs for the instructions of "
                            "latents files (train-slotdit --text-features)")
    p.add_argument("--latents", required=True, nargs="+", help="latents files (encode-latents)")
    p.add_argument("--out", required=True, help="text features file (.safetensors)")
    p.add_argument("--text-encoder", default="minilm", help="minilm (the default)")
    _run_options(p, progress=False)

    p = sub.add_parser("train-slotdit", help="train the SlotDiT predictor on cached latents")
    p.add_argument("--latents", required=True, nargs="+",
                   help="one or more latents files from encode-latents (one slot model), "
                        "sampled together")
    p.add_argument("--preset", help="cpu (default) or paper; with --init: the init's")
    p.add_argument("--out", required=True, help="run folder: checkpoint, logs, pictures")
    p.add_argument("--val-latents", help="validation latents (default: hold out 10%%)")
    p.add_argument("--slot-checkpoint", help="stage-1 model, to decode frames in validation")
    p.add_argument("--idm", help="a frozen IDM checkpoint of the same latents: its actions on "
                                 "the denoised slots are held to the dataset's (weight: --set "
                                 "idm_weight=..., default 0.1; not in SlotDiT)")
    p.add_argument("--readout", help="a frozen object-state readout of the same slot model: "
                                     "its positions in the denoised slots are held to those in "
                                     "the true ones (weight: --set readout_weight=..., default "
                                     "0.001 per cm^2; not in SlotDiT)")
    p.add_argument("--init", help="fine-tune: start from this SlotDiT checkpoint's weights, "
                                  "architecture and diffusion settings (--set overrides these)")
    p.add_argument("--text-features", help="the text encoder's outputs from encode-text, for a "
                                           "machine where the encoder is not installed")
    p.add_argument("--steps", type=int, help="training steps (default 4000)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a DiT, diffusion or training field, e.g. --set hidden=256")
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--ckpt-every", type=int, default=500)
    p.add_argument("--max-minutes", type=float)
    _run_options(p)
    p = sub.add_parser("imagine-latents",
                       help="SlotDiT's plans from frames of a latents file, with the actions "
                            "really taken, for training the IDM on predicted slots")
    p.add_argument("--latents", required=True, help="true latents to start plans from")
    p.add_argument("--predictor", required=True, help="a SlotDiT checkpoint folder")
    p.add_argument("--out", required=True)
    p.add_argument("--plans", type=int, required=True)
    p.add_argument("--horizon", type=int, default=9)
    p.add_argument("--sampling-steps", type=int, default=10,
                   help="DDIM steps, as the agent will use (default 10)")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--seed", type=int, default=0)
    _run_options(p)
    p = sub.add_parser("train-idm", help="train the inverse dynamics model on cached latents")
    p.add_argument("--latents", required=True, nargs="+",
                   help="one or more latents files (e.g. true and imagined), sampled together")
    p.add_argument("--val-latents", nargs="+", help="validation latents (default: hold out 10%%)")
    p.add_argument("--init", help="an IDM checkpoint to fine-tune from")
    p.add_argument("--out", required=True)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--pairs", default="auto",
                   choices=["auto", "consecutive", "first_last", "first_ahead"],
                   help="frame pairs: consecutive (LanguageTable), first and last of each "
                        "pick-and-place (CLIPort), or its first and the frame --ahead later "
                        "(what CLIPort's open-loop agent reads); auto picks by the action's size")
    p.add_argument("--ahead", type=int,
                   help="with --pairs first_ahead: frames from a pick-and-place's first to the "
                        "second frame of its pair (the agent's plan reach, e.g. 54)")
    p.add_argument("--max-minutes", type=float)
    _run_options(p)

    p = sub.add_parser("train-readout",
                       help="train the object-state readout of image slots (resumable)")
    p.add_argument("--slots-latents", required=True, help="image-slot latents of a dataset")
    p.add_argument("--state-latents", required=True, help="state latents of the same dataset")
    p.add_argument("--val-slots-latents", help="validation image-slot latents")
    p.add_argument("--val-state-latents", help="validation state latents of the same frames")
    p.add_argument("--out", required=True)
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--max-minutes", type=float)
    _run_options(p)

    p = sub.add_parser("eval-plans", help="score a predictor's plans offline: the IDM's actions "
                                          "on them against the oracle's, on held-out latents")
    p.add_argument("--predictor", required=True, help="SlotDiT checkpoint")
    p.add_argument("--idm", required=True, help="IDM checkpoint")
    p.add_argument("--latents", required=True, help="held-out latents (encode-latents)")
    p.add_argument("--horizon", type=int, default=9, help="planned frames (default 9)")
    p.add_argument("--samples", type=int, default=3, help="plans per start frame (default 3)")
    p.add_argument("--every", type=int, default=9,
                   help="start a plan every N frames of each episode (default 9)")
    p.add_argument("--sampling-steps", type=int, default=10, help="DDIM steps (default 10)")
    p.add_argument("--guidance-scale", type=float, help="default: the checkpoint's")
    p.add_argument("--guidance", help="what guidance drops: history+text or text (default: the "
                                      "checkpoint's)")
    p.add_argument("--schedule", choices=("full", "pyramid"),
                   help="sampling order of the new frames (default: the checkpoint's, full)")
    p.add_argument("--episodes", type=int,
                   help="score the first N episodes of the latents only (default: all)")
    p.add_argument("--candidates", type=int, default=1,
                   help="plans sampled per start; the one --select picks is scored (default 1)")
    p.add_argument("--select", default="medoid", choices=("medoid", "text"),
                   help="which candidate, as the agent's option: the medoid, or the plan the "
                        "instruction explains best (default medoid)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--readout", help="an object-state readout of the image slots: also score "
                                     "how far from the true places each planned frame puts the "
                                     "effector and the blocks (cm)")
    p.add_argument("--json", help="also write the scores here")
    _run_options(p, progress=False)
    p = sub.add_parser("ship", help="copy a trained run into assets/checkpoints with a manifest")
    p.add_argument("run")
    p.add_argument("--dest", required=True, help="e.g. assets/checkpoints/slots_lt_block4_wide")
    p.add_argument("--scores", help="JSON file of scores to record")
    p.add_argument("--command", dest="commands", action="append", default=[],
                   help="a reproducing command (repeatable)")
    p.add_argument("--dtype", default="float32", choices=["float32", "float16"])
    p.add_argument("--notes", default="")

    p = sub.add_parser("plot-curves", help="plot a metric of several runs against minutes")
    p.add_argument("runs", nargs="+", metavar="LABEL=RUN", help="label=run folder")
    p.add_argument("--metric", default="fg_ari")
    p.add_argument("--log", default="val.csv", help="val.csv or train.csv")
    p.add_argument("--x", default="wall_s", choices=["wall_s", "step"])
    p.add_argument("--target", type=float, help="draw a goal line")
    p.add_argument("--title", default="")
    p.add_argument("--out", required=True, help="PNG path")

    p = sub.add_parser("plot-success",
                       help="plot eval success rates against the predictor's training steps")
    p.add_argument("curves", nargs="+", metavar="LABEL=EVAL[@STEPS],...",
                   help="label=comma-separated `sandbox eval` folders (@STEPS when the run "
                        "predates its checkpoint record) or recorded results "
                        "SUCCESSES/EPISODES@STEPS")
    p.add_argument("--target", action="append", default=[], metavar="LABEL=PERCENT")
    p.add_argument("--title", default="")
    p.add_argument("--out", required=True, help="PNG path")
    args = parser.parse_args(argv)

    if args.command == "ship":
        from agents.ship import ship

        scores = json.loads(Path(args.scores).read_text()) if args.scores else {}
        print(ship(args.run, args.dest, args.commands, scores, args.dtype, args.notes))
        return 0

    if args.command == "plot-curves":
        from agents.curves import plot_curves

        runs = {}
        for item in args.runs:
            if "=" not in item:
                raise SystemExit(f"runs are LABEL=FOLDER, got {item!r}")
            label, folder = item.split("=", 1)
            runs[label] = folder
        print(plot_curves(runs, args.metric, args.out, args.x, args.log, args.title,
                          args.target))
        return 0

    if args.command == "plot-success":
        from agents.curves import parse_point, plot_success

        curves, targets = {}, {}
        for item in args.curves + args.target:
            if "=" not in item:
                raise SystemExit(f"expected LABEL=..., got {item!r}")
        for item in args.curves:
            label, folders = item.split("=", 1)
            points = []
            for f in folders.split(","):
                try:
                    points.append(parse_point(f))
                except ValueError as exc:
                    raise SystemExit(f"plot-success: {exc}") from None
            curves[label] = points
        for item in args.target:
            label, value = item.split("=", 1)
            if label not in curves:
                raise SystemExit(f"plot-success: --target {label!r} names no curve; the curves "
                                 f"are {', '.join(map(repr, curves))}")
            targets[label] = float(value)
        print(plot_success(curves, args.out, targets, args.title))
        return 0

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    device = None
    if getattr(args, "device", None) is not None:
        from agents.device import resolve

        try:
            device = resolve(args.device)
        except ValueError as exc:
            raise SystemExit(f"{args.command}: {exc}") from None

    if args.command == "train-slots":
        from agents.slots.config import preset
        from agents.slots.train import train_slots

        overrides = _overrides(args.set)
        if args.steps:
            overrides["total_steps"] = args.steps
        try:
            cfg = preset(args.preset, **overrides)
        except (ValueError, TypeError) as exc:
            raise SystemExit(f"bad slot config: {exc}") from exc
        result = train_slots(cfg, args.data, args.out, args.val_data, args.val_every,
                             args.ckpt_every, max_episodes=args.max_episodes,
                             max_minutes=args.max_minutes, progress=not args.no_progress,
                             device=device)
        print(json.dumps({k: v for k, v in result.items()}, indent=2, default=str))
        return 0

    if args.command == "encode-latents":
        from agents.slots.encode import encode_slots
        from agents.state_slots import state_slots

        if args.state == bool(args.slots):
            raise SystemExit("give exactly one of --slots CHECKPOINT or --state")
        if args.frame_stride < 1 or args.rest_frames < 0:
            raise SystemExit(f"--frame-stride must be at least 1 (got {args.frame_stride}) and "
                             f"--rest-frames at least 0 (got {args.rest_frames})")
        if args.state and args.encoding != "recurrent":
            raise SystemExit("--encoding applies to a slot model's slots, not to --state")
        if args.state:
            from agents.latents import Latents

            like = Latents.load(args.names_from).spec if args.names_from else {}
            lat = state_slots(args.data, args.max_episodes, like.get("names"),
                              num_slots=like.get("num_slots"))
        else:
            from agents.checkpoint import CheckpointError
            from agents.slots.train import load_model

            try:
                model = load_model(args.slots)
            except CheckpointError as exc:
                raise SystemExit(str(exc)) from exc
            lat = encode_slots(model, args.data, args.slots, args.seed, args.max_episodes,
                               encoding=args.encoding, device=device)
        if args.frame_stride != 1:
            lat = lat.strided(args.frame_stride)
        if args.rest_frames:
            lat = lat.rested(args.rest_frames)
        path = lat.save(args.out)
        print(f"{lat.num_episodes} episodes, {len(lat.slots)} frames of "
              f"{tuple(lat.slots.shape[1:])} {lat.spec['representation']} latents -> {path}")
        return 0

    if args.command == "train-slotdit":
        from dataclasses import fields

        from agents.slotdit.diffusion import DiffusionConfig
        from agents.slotdit.model import DiTConfig
        from agents.slotdit.model import preset as dit_preset
        from agents.slotdit.train import TrainConfig, train_slotdit

        groups = {cls: {} for cls in (DiTConfig, DiffusionConfig, TrainConfig)}
        for key, value in _overrides(args.set).items():
            owner = [c for c in groups if key in {f.name for f in fields(c)}]
            if not owner:
                raise SystemExit(f"unknown setting {key!r}: not a DiT, diffusion or training "
                                 f"field")
            groups[owner[0]][key] = value
        if args.steps:
            groups[TrainConfig]["steps"] = args.steps
        if args.idm:
            groups[TrainConfig]["idm"] = args.idm
        if args.readout:
            groups[TrainConfig]["readout"] = args.readout
        try:
            if args.init:                     # the init's architecture and diffusion recipe
                cfg, dcfg = _init_configs(args.init, args.preset, groups[DiTConfig],
                                          groups[DiffusionConfig])
            else:
                cfg = dit_preset(args.preset or "cpu", **groups[DiTConfig])
                dcfg = DiffusionConfig(**{"window": cfg.window, **groups[DiffusionConfig]})
            tcfg = TrainConfig(**groups[TrainConfig])
        except (ValueError, TypeError) as exc:
            raise SystemExit(f"bad SlotDiT config: {exc}") from exc
        from agents.checkpoint import CheckpointError
        from agents.idm.consistency import IDMConsistency
        from agents.readout.consistency import ReadoutConsistency

        try:
            result = train_slotdit(args.latents, args.out, cfg, dcfg, tcfg, args.slot_checkpoint,
                                   args.val_latents, args.val_every, args.ckpt_every,
                                   progress=not args.no_progress, max_minutes=args.max_minutes,
                                   init=args.init, device=device,
                                   text_features=args.text_features,
                                   auxiliary=[*IDMConsistency.from_config(tcfg),
                                              *ReadoutConsistency.from_config(tcfg)])
        except CheckpointError as exc:         # a missing, corrupt or mismatched --init
            raise SystemExit(str(exc)) from exc
        except (ValueError, FileNotFoundError) as exc:  # bad latents, text features, --out
            raise SystemExit(f"train-slotdit: {exc}") from exc
        print(json.dumps(result, indent=2, default=str))
        return 0

    if args.command == "encode-text":
        from agents.latents import Latents
        from agents.slotdit.text import make_text_encoder, save_text_features

        try:
            texts = [t for f in args.latents for t in Latents.load(f).instructions]
            encoder = make_text_encoder(args.text_encoder)
            path = save_text_features(encoder, texts, args.out)
        except (ValueError, FileNotFoundError, TypeError) as exc:
            raise SystemExit(f"encode-text: {exc}") from exc
        print(f"{len(set(texts))} instructions of {len(args.latents)} latents file(s) -> {path}")
        return 0

    if args.command == "train-idm":
        from agents.idm.train import check_ahead, train_idm

        try:
            check_ahead(args.pairs, args.ahead)       # before the latents are read
        except ValueError as exc:
            raise SystemExit(f"--pairs / --ahead: {exc}") from exc
        result = train_idm(args.latents, args.out, None, args.steps, args.batch_size, args.lr,
                           val_latents=args.val_latents, val_every=args.val_every,
                           progress=not args.no_progress, max_minutes=args.max_minutes,
                           pairs=args.pairs, init=args.init, ahead=args.ahead, device=device)
        print(json.dumps(result, indent=2, default=str))
        return 0

    if args.command == "train-readout":
        from agents.readout.train import train_readout

        try:
            result = train_readout(args.slots_latents, args.state_latents, args.out,
                                   args.val_slots_latents, args.val_state_latents, args.steps,
                                   args.batch_size, args.lr, val_every=args.val_every,
                                   progress=not args.no_progress, max_minutes=args.max_minutes)
        except (ValueError, FileNotFoundError) as exc:
            raise SystemExit(f"train-readout: {exc}") from exc
        print(json.dumps(result, indent=2, default=str))
        return 0

    if args.command == "imagine-latents":
        from agents.checkpoint import CheckpointError
        from agents.idm.imagined import imagine_file

        try:
            lat = imagine_file(args.latents, args.predictor, args.out, args.plans, args.horizon,
                               args.sampling_steps, args.seed, args.batch_size,
                               progress=not args.no_progress, device=device)
        except (CheckpointError, ValueError, FileNotFoundError) as exc:
            raise SystemExit(str(exc)) from exc
        print(f"{lat.num_episodes} plans of {args.horizon} frames -> {args.out}")
        return 0

    if args.command == "eval-plans":
        from agents.checkpoint import CheckpointError
        from agents.control.plan_quality import score_plans
        from agents.idm.train import load_idm
        from agents.latents import Latents
        from agents.readout.model import load_readout_of
        from agents.slotdit.predictor import load_predictor
        from sandbox.atomic import write_text_atomic

        try:
            predictor = load_predictor(args.predictor, args.sampling_steps, args.guidance,
                                       args.schedule).to(device)
            lat = Latents.load(args.latents)
            readout = (load_readout_of(args.readout, lat.spec, "--readout", "the latents")
                       if args.readout else None)
            scores = score_plans(predictor, load_idm(args.idm), lat, args.horizon,
                                 args.samples, args.every, args.guidance_scale, args.seed,
                                 readout=readout, episodes=args.episodes,
                                 candidates=args.candidates, select=args.select)
        except (CheckpointError, ValueError, FileNotFoundError) as exc:
            raise SystemExit(f"eval-plans: {exc}") from exc
        scores.update(predictor=args.predictor, idm=args.idm, latents=args.latents,
                      readout=args.readout,
                      sampling_steps=args.sampling_steps, guidance=args.guidance,
                      schedule=args.schedule, seed=args.seed, first_episodes=args.episodes)
        text = json.dumps(scores, indent=2)
        print(text)
        if args.json:
            write_text_atomic(Path(args.json), text + "\n")
        return 0

    if args.command == "eval-slots":
        import numpy as np

        from agents.checkpoint import CheckpointError, check_framing
        from agents.slots.clips import EpisodeClips
        from agents.slots.scoring import score
        from agents.slots.train import load_model, validation_picture
        from sandbox.atomic import write_text_atomic
        from sandbox.dataset.reader import SandboxDataset

        try:
            model = load_model(args.checkpoint)
            check_framing(args.checkpoint, SandboxDataset(args.data))
        except (CheckpointError, ValueError) as exc:
            raise SystemExit(str(exc)) from exc
        length = args.clip_length or model.cfg.clip_length
        clips = EpisodeClips.load(args.data, model.cfg)
        windows = clips.windows(length)
        if not windows:
            raise SystemExit(f"no episode in {args.data} has {length} frames")
        idx = np.linspace(0, len(windows) - 1, min(args.clips, len(windows))).astype(int)
        windows = [windows[i] for i in idx]
        scores = score(model, clips, windows, length, seed=model.cfg.seed)
        scores.update(checkpoint=str(args.checkpoint), data=str(args.data), clip_length=length,
                      method=model.cfg.method)
        text = json.dumps(scores, indent=2)
        print(text)
        if args.json:
            write_text_atomic(Path(args.json), text + "\n")
        if args.picture:
            validation_picture(model, clips, windows[0], length, Path(args.picture),
                               f"{model.cfg.method}  FG-ARI {scores['fg_ari']:.3f}")
        return 0
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
