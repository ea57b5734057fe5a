"""Per-feature statistics as lerobot computes them: per episode, then aggregated.

Numeric features (state, action, the scalar frame columns) get min, max, mean, std, count and
the quantiles q01..q99 over an episode's frames; the camera gets per-channel stats of sampled
frames scaled to 0..1. :func:`aggregate_stats` combines per-episode stats into the dataset's
(``meta/stats.json``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = ("q01", "q10", "q50", "q90", "q99")


def numeric_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """lerobot's per-episode stats of an (N, ...) array over axis 0 (scalars become (1,))."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    stats = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
        "count": np.array([len(x)], dtype=np.int64),
    }
    qs = np.quantile(x, QUANTILES, axis=0)
    for key, q in zip(QUANTILE_KEYS, qs):
        stats[key] = q
    return stats


def _sample_indices(n: int) -> np.ndarray:
    """lerobot's image-stats sampling: up to ~n^0.75 (100..10000) evenly spaced frames."""
    num = n if n < 100 else max(100, min(int(n ** 0.75), 10_000))
    return np.round(np.linspace(0, n - 1, num)).astype(int)


def image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel stats of sampled frames scaled to 0..1, shaped (3, 1, 1) like lerobot's."""
    sample = frames[_sample_indices(len(frames))]
    h, w = sample.shape[1:3]
    if max(h, w) >= 300:  # lerobot's auto_downsample_height_width
        step = int(w / 150) if w > h else int(h / 150)
        sample = sample[:, ::step, ::step]
    x = sample.reshape(-1, 3).astype(np.float64) / 255.0
    stats = {
        "min": x.min(axis=0),
        "max": x.max(axis=0),
        "mean": x.mean(axis=0),
        "std": x.std(axis=0),
    }
    qs = np.quantile(x, QUANTILES, axis=0)
    for key, q in zip(QUANTILE_KEYS, qs):
        stats[key] = q
    stats = {k: v.reshape(3, 1, 1) for k, v in stats.items()}
    stats["count"] = np.array([len(sample)], dtype=np.int64)
    return stats


def aggregate_stats(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """lerobot's aggregation: exact min/max/mean/std (parallel variance), count-weighted
    quantiles."""
    counts = np.array([s["count"][0] for s in per_episode], dtype=np.float64)
    total = counts.sum()
    shape = (-1,) + (1,) * np.asarray(per_episode[0]["mean"]).ndim
    w = counts.reshape(shape)
    means = np.stack([s["mean"] for s in per_episode])
    variances = np.stack([np.square(s["std"]) for s in per_episode])
    mean = (means * w).sum(axis=0) / total
    var = ((variances + np.square(means - mean)) * w).sum(axis=0) / total
    out = {
        "min": np.min(np.stack([s["min"] for s in per_episode]), axis=0),
        "max": np.max(np.stack([s["max"] for s in per_episode]), axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([int(total)], dtype=np.int64),
    }
    for key in QUANTILE_KEYS:
        out[key] = (np.stack([s[key] for s in per_episode]) * w).sum(axis=0) / total
    return out


def stats_to_json(stats: dict[str, np.ndarray]) -> dict[str, Any]:
    return {k: np.asarray(v).tolist() for k, v in stats.items()}
