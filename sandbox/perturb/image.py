"""Perturbation factors of the camera image itself: sensor noise and blur, applied to every
image the env returns (``obs["rgb"]`` and ``render()``), drawn afresh per image from the
episode's perturbation generator."""

from __future__ import annotations

import cv2
import numpy as np

from sandbox.perturb.factor import FactorDoc, ImageFactor

REFERENCE_HEIGHT = 180   # blur radii are given for 180-px-high images and scale with height


class ImageNoise(ImageFactor):
    name = "image_noise"
    doc = FactorDoc("vision", "Gaussian noise on every pixel and channel of the camera image",
                    ("sigma 3 grey levels", "sigma 8", "sigma 16"))
    SIGMA = (0.0, 3.0, 8.0, 16.0)

    def apply(self, rgb: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
        noise = rng.normal(0.0, self.SIGMA[level], size=rgb.shape)
        return np.clip(rgb.astype(np.float32) + noise, 0, 255).astype(np.uint8)


class ImageBlur(ImageFactor):
    name = "image_blur"
    doc = FactorDoc("vision", "Gaussian blur of the camera image (defocus)",
                    ("sigma 0.6 px at 180 px high", "sigma 1.2 px", "sigma 2.0 px"))
    SIGMA = (0.0, 0.6, 1.2, 2.0)

    def apply(self, rgb: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
        sigma = self.SIGMA[level] * rgb.shape[0] / REFERENCE_HEIGHT
        return cv2.GaussianBlur(np.ascontiguousarray(rgb), (0, 0), sigmaX=sigma, sigmaY=sigma,
                                borderType=cv2.BORDER_REFLECT)


IMAGE_FACTORS = (ImageNoise(), ImageBlur())
