"""The image factors of :mod:`.perturb`: what is done to the rendered uint8 image.

They act on the stored image, after supersample downscaling and the disc task's crop, in the
registry's order (a patch on the lens, blur, sensor noise, JPEG). Each is a pure function of
the image, the perturbation, the episode and the frame's step, so a frame is perturbed the same
way however often it is rendered.
"""

from __future__ import annotations

import cv2
import numpy as np

from lit_attention.sim.perturb import FACTORS, Perturbation, components, perturbation_rng

OCCLUSION_GREY = 128  # the patch's grey level
OCCLUSION_ASPECT = (0.5, 2.0)  # the patch's width / height, drawn per episode


def occlusion_box(
    shape: tuple[int, ...], fraction: float, rng: np.random.Generator
) -> tuple[int, int, int, int]:
    """A patch ``(x0, y0, x1, y1)`` of about ``fraction`` of an image of ``shape``'s area, at a
    uniformly drawn place inside it."""
    height, width = shape[:2]
    area = fraction * width * height
    w = int(min(width, round(np.sqrt(area * rng.uniform(*OCCLUSION_ASPECT)))))
    h = int(min(height, round(area / max(w, 1))))
    x0, y0 = int(rng.integers(0, width - w + 1)), int(rng.integers(0, height - h + 1))
    return x0, y0, x0 + w, y0 + h


def occluded(image: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    x0, y0, x1, y1 = box
    out = image.copy()
    out[y0:y1, x0:x1] = OCCLUSION_GREY
    return out


def blurred(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur; OpenCV sizes the kernel from ``sigma`` (about 6 sigma wide)."""
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma)


def noisy(image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Additive Gaussian noise of ``sigma`` grey levels per pixel and channel, clipped."""
    noise = rng.normal(0.0, sigma, image.shape)
    return np.clip(np.rint(image.astype(np.float64) + noise), 0, 255).astype(np.uint8)


def compressed(image: np.ndarray, quality: int) -> np.ndarray:
    """The image after a JPEG round trip at ``quality``."""
    ok, data = cv2.imencode(".jpg", image[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("OpenCV could not encode the frame as JPEG")
    return np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[:, :, ::-1])


def perturb_image(
    image: np.ndarray,
    perturbation: Perturbation | None,
    task_kind: str,
    key: int,
    step: int,
) -> np.ndarray:
    """``image`` (RGB uint8) of frame ``step`` of episode ``key`` under the image factors of
    ``perturbation``: the patch placed once per episode, the noise drawn per frame."""
    for part in components(perturbation, task_kind):
        factor = FACTORS[part.factor]
        if factor.stage != "image":
            continue
        value = factor.settings[part.strength - 1]
        if part.factor == "occlusion":
            rng = perturbation_rng(part, key, part.factor)
            image = occluded(image, occlusion_box(image.shape, value, rng))
        elif part.factor == "blur":
            image = blurred(image, value)
        elif part.factor == "sensor_noise":
            image = noisy(image, value, perturbation_rng(part, key, part.factor, step))
        elif part.factor == "jpeg":
            image = compressed(image, value)
    return image
