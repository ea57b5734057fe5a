"""Look inside a generated dataset: ``info_text`` (counts, tasks, instructions, sizes) and
``show`` (one episode as an mp4 with its masks beside it, and a contact-sheet PNG)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from sandbox.atomic import atomic_path
from sandbox.dataset.reader import SandboxDataset
from sandbox.video import write_video

_HUES = np.arange(0, 180, 11, dtype=np.uint8)
_PALETTE = np.concatenate([  # label 0 (background) black, then distinct saturated hues
    np.zeros((1, 3), np.uint8),
    cv2.cvtColor(np.stack([_HUES, np.full_like(_HUES, 200), np.full_like(_HUES, 255)], -1)[None],
                 cv2.COLOR_HSV2RGB)[0],
])


def _folder_mb(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6 if path.exists() else 0.0


def _dataset_mb(root: Path) -> float:
    return sum(_folder_mb(root / part) for part in ("meta", "data", "videos", "extras"))


def info_text(path: str | Path, top: int = 10) -> str:
    data = SandboxDataset(path)
    root = Path(path)
    lengths = [data.length(e) for e in range(data.num_episodes)]
    counts = Counter(data.instruction(e) for e in range(data.num_episodes))
    info = data.info
    video = info["features"][data.camera_key]
    lines = [
        f"dataset {root} (LeRobot {info['codebase_version']}, robot {info.get('robot_type')})",
        f"  episodes {data.num_episodes}, frames {data.num_frames}, fps {data.fps:g}, "
        f"length mean {np.mean(lengths):.1f} (min {min(lengths)}, max {max(lengths)})",
        f"  camera {data.camera_key}: {video['shape'][0]}x{video['shape'][1]}, "
        f"{video.get('info', {}).get('video.codec', '?')}, framing {data.framing}",
        f"  tasks (distinct instructions) {len(data.tasks)}",
        f"  sizes: data {_folder_mb(root / 'data'):.1f} MB, videos {_folder_mb(root / 'videos'):.1f}"
        f" MB, extras {_folder_mb(root / 'extras'):.1f} MB, meta {_folder_mb(root / 'meta'):.2f} "
        f"MB; {_dataset_mb(root) / max(1, data.num_episodes):.2f} MB per episode "
        f"(staging/ {_folder_mb(root / 'staging'):.1f} MB more, shared video links included)",
        f"  provenance: {info.get('sandbox', {})}",
        f"  top instructions:",
    ]
    lines += [f"    {n:5d}  {text}" for text, n in counts.most_common(top)]
    return "\n".join(lines)


def overlay(frame: np.ndarray, labels: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """The frame with each object's mask tinted in its own colour."""
    colours = _PALETTE[np.minimum(labels, len(_PALETTE) - 1)]
    out = frame.astype(np.float32)
    on = labels > 0
    out[on] = (1 - alpha) * out[on] + alpha * colours[on]
    return out.astype(np.uint8)


def show(path: str | Path, episode: int, out: str | Path | None = None,
         sheet_frames: int = 8) -> list[Path]:
    data = SandboxDataset(path)
    if not 0 <= episode < data.num_episodes:
        raise IndexError(f"episode {episode} out of range 0..{data.num_episodes - 1}")
    out = Path(out) if out is not None else Path(path) / "inspect"
    out.mkdir(parents=True, exist_ok=True)
    frames = data.frames(episode)
    masks = data.masks(episode)
    pairs = [np.concatenate([f, overlay(f, m)], axis=1) for f, m in zip(frames, masks)]
    video = write_video(out / f"episode_{episode:06d}.mp4", pairs, fps=int(round(data.fps)),
                        caption=data.instruction(episode))
    picks = np.linspace(0, len(pairs) - 1, min(sheet_frames, len(pairs))).astype(int)
    sheet = np.concatenate([pairs[i] for i in picks], axis=0)
    png = out / f"episode_{episode:06d}.png"
    with atomic_path(png) as tmp:
        cv2.imwrite(str(tmp), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return [video, png]
