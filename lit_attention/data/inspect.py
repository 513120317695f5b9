"""Summaries and preview montages of a dataset cache (``lit-attention inspect``)."""

from __future__ import annotations

import cv2
import numpy as np

from lit_attention import keys
from lit_attention.data.cache import Dataset
from lit_attention.preprocess import BASE_SIZE, centred_boxes, resize_images
from lit_attention.sim.scenes import TargetPlacement
from lit_attention.sim.task import REACHING

BLANK_STD = 5.0
"""A window is blank when the standard deviation of its grey levels (of 255) is below this."""
WINDOWS = {"32x24": (32, 24), "64x48": (64, 48), "full": BASE_SIZE}
"""Windows checked for blankness, cut from the 128x96 image exactly as ``preprocess`` does."""
DISTANCE_BANDS = (0.0, 0.1, 0.3, 0.6, np.inf)
"""Bands (m) of the camera's distance to the target centre for the blank-crop breakdown."""
TARGET_MARKER_COLOUR = (255, 0, 255)
"""RGB of the target marker, pure magenta: no scene object has it (the nearest fixed ones,
Scene 3's and 4's pink distractors, have a green channel near 100; the targets' and tables'
noise is grey). On rendered frames of all five scenes the nearest pixel is 108 RGB units away
(80 with random distractors); the former pure green came within 86 in Scene 1 (its cone)."""
LABEL_FONT = cv2.FONT_HERSHEY_PLAIN
LABEL_SCALE = 0.8  # "step 28  12.3 cm" is 110x12 pixels: it fits a 2x frame of a 64x48 image


def summarise(dataset: Dataset) -> dict:
    """Counts, demonstration lengths and per-component action statistics."""
    lengths = np.array([s.stop - s.start for s in dataset.demo_slices()])
    actions = np.asarray(dataset.arrays[keys.ACTION], dtype=np.float64)
    counts = dataset.manifest["counts"]
    return {
        "root": str(dataset.root),
        "scene": dataset.scene,
        "distractors": dataset.manifest["generator"]["distractors"],
        "expert_noise": dataset.manifest["generator"]["expert_noise"],
        "target_placement": dataset.manifest["generator"]["target_placement"],
        "textures": dataset.manifest["generator"]["textures"],
        "image_size": list(dataset.image_size),
        "demos": dataset.num_demos,
        "samples": len(dataset),
        "backtrack_samples": int(np.asarray(dataset.arrays[keys.IS_BACKTRACK]).sum()),
        "test_trajectories": len(dataset.test_trajectories),
        "mean_demo_length": float(lengths.mean()),
        "mean_steps_to_arrival": counts["mean_steps_to_arrival"],
        "target_outside_first_frame": first_frames_outside(dataset),
        # the disc expert goes through two waypoints: a straight line says nothing there
        "lateral_deviation_m": lateral_deviation(dataset)
        if dataset.task.kind == REACHING
        else None,
        "blank_windows": crop_informativeness(dataset),
        "actions": {
            name: {
                "mean": float(actions[:, i].mean()),
                "std": float(actions[:, i].std()),
                "min": float(actions[:, i].min()),
                "max": float(actions[:, i].max()),
            }
            for i, name in enumerate(keys.ACTION_COMPONENTS)
        },
    }


def blank_window_mask(dataset: Dataset, window: tuple[int, int]) -> np.ndarray:
    """Per frame, whether the window centred on the target pixel is blank (see ``BLANK_STD``)."""
    images = resize_images(np.asarray(dataset.arrays[keys.IMAGE]), *BASE_SIZE)
    scale = np.array([BASE_SIZE[0] / dataset.image_size[0], BASE_SIZE[1] / dataset.image_size[1]])
    pixels = np.asarray(dataset.arrays[keys.TARGET_PIXEL]) * scale
    boxes = centred_boxes(pixels, window, BASE_SIZE).astype(int)
    blank = np.empty(len(images), bool)
    for i, (image, (x0, y0, x1, y1)) in enumerate(zip(images, boxes, strict=True)):
        grey = cv2.cvtColor(np.ascontiguousarray(image[y0:y1, x0:x1]), cv2.COLOR_RGB2GRAY)
        blank[i] = grey.std() < BLANK_STD
    return blank


def crop_informativeness(dataset: Dataset) -> dict:
    """Blank-window fractions per window, over all frames and by distance to the target."""
    distance = np.linalg.norm(np.asarray(dataset.arrays[keys.RELATIVE_POSE])[:, :3], axis=1)
    band = np.digitize(distance, DISTANCE_BANDS[1:-1])
    counts = np.bincount(band, minlength=len(DISTANCE_BANDS) - 1)
    windows = {}
    for name, window in WINDOWS.items():
        blank = blank_window_mask(dataset, window)
        per_band = np.bincount(band, weights=blank, minlength=len(counts))
        windows[name] = {
            "all": float(blank.mean()),
            "bands": [float(b / c) if c else None for b, c in zip(per_band, counts, strict=True)],
        }
    return {
        "threshold_grey_std": BLANK_STD,
        "bands_m": [
            [low, None if high == np.inf else high]
            for low, high in zip(DISTANCE_BANDS[:-1], DISTANCE_BANDS[1:], strict=True)
        ],
        "band_frames": counts.tolist(),
        "windows": windows,
    }


def lateral_deviation(dataset: Dataset) -> dict[str, float]:
    """How far demonstrations stray from the straight line from their start to the target
    point: per demonstration the largest distance of an approach frame's camera position from
    that line (m), then the median and 90th percentile over demonstrations. Clean expert
    demonstrations move straight (a few millimetres); DART noise makes them wander."""
    positions = np.asarray(dataset.arrays[keys.CAMERA_POSE], dtype=np.float64)[:, :3]
    backtrack = np.asarray(dataset.arrays[keys.IS_BACKTRACK])
    targets = dataset.target_points()
    largest = []
    for demo in dataset.demo_slices():
        path = positions[demo][~backtrack[demo]]
        line = targets[demo.start] - path[0]
        direction = line / max(np.linalg.norm(line), 1e-12)
        offsets = path - path[0]
        along = offsets @ direction
        largest.append(np.linalg.norm(offsets - along[:, None] * direction, axis=1).max())
    return {"median": float(np.median(largest)), "p90": float(np.percentile(largest, 90))}


def first_frames_outside(dataset: Dataset) -> float:
    """Fraction of demonstrations whose target centre is outside the first frame."""
    width, height = dataset.image_size
    first = np.asarray(dataset.arrays[keys.TARGET_PIXEL])[[s.start for s in dataset.demo_slices()]]
    inside = np.isfinite(first).all(1) & (first >= 0).all(1)
    inside &= (first[:, 0] < width) & (first[:, 1] < height)
    return float(1.0 - inside.mean())


def format_summary(summary: dict) -> str:
    lines = [
        f"dataset        {summary['root']}",
        f"scene          {summary['scene']} (distractors: {summary['distractors']}, target "
        f"placement: {summary['target_placement']}, expert noise {summary['expert_noise']:g}, "
        f"{summary['textures']} textures)",
        f"images         {summary['samples']} at {summary['image_size'][0]}x"
        f"{summary['image_size'][1]} ({summary['backtrack_samples']} backtrack)",
        f"demos          {summary['demos']}, mean length {summary['mean_demo_length']:.1f} "
        f"samples, mean {summary['mean_steps_to_arrival']:.1f} steps to arrival",
        f"test episodes  {summary['test_trajectories']}",
        f"first frames   {100 * summary['target_outside_first_frame']:.1f}% of demos start with "
        "the target centre outside the image",
    ]
    deviation = summary["lateral_deviation_m"]
    if deviation is not None:
        lines.append(
            f"path           lateral deviation from the straight start-to-target line: median "
            f"{100 * deviation['median']:.1f} cm, 90th percentile {100 * deviation['p90']:.1f} cm"
        )
    lines += [
        "actions        mean     std      min      max",
    ]
    for name, stats in summary["actions"].items():
        lines.append(
            f"  {name:<12} {stats['mean']:+.3f}  {stats['std']:.3f}   "
            f"{stats['min']:+.3f}   {stats['max']:+.3f}"
        )
    return "\n".join(lines + _format_blank_windows(summary["blank_windows"]))


def _format_blank_windows(blank: dict) -> list[str]:
    bands = [f"{lo * 100:.0f}-{hi * 100:.0f} cm" if hi else f">{lo * 100:.0f} cm"
             for lo, hi in blank["bands_m"]]  # fmt: skip
    lines = [
        f"blank windows  grey-level std < {blank['threshold_grey_std']:g}, by distance from the "
        "camera to the target centre",
        f"  {'window':<8} {'all':>6} " + " ".join(f"{b:>10}" for b in bands),
        f"  {'frames':<8} {sum(blank['band_frames']):>6} "
        + " ".join(f"{n:>10}" for n in blank["band_frames"]),
    ]
    for name, stats in blank["windows"].items():
        cells = ["-" if f is None else f"{100 * f:.1f}%" for f in stats["bands"]]
        lines.append(
            f"  {name:<8} {100 * stats['all']:5.1f}% " + " ".join(f"{c:>10}" for c in cells)
        )
    return lines


def draw_marker(
    image: np.ndarray, pixel: np.ndarray, colour=TARGET_MARKER_COLOUR, scale: int = 1
) -> None:
    """Draw a cross at a ``(x, y)`` pixel in place (RGB image, already upscaled by ``scale``)."""
    if not np.all(np.isfinite(pixel)):
        return
    centre = (int(pixel[0] * scale), int(pixel[1] * scale))
    cv2.drawMarker(image, centre, colour, cv2.MARKER_CROSS, markerSize=6 * scale, thickness=1)


def draw_label(image: np.ndarray, text: str) -> None:
    """Write ``text`` (one line per ``\\n``) small in the top-left corner in place: white on a
    black outline, legible over any scene (and never in the marker's colour)."""
    y = 3
    for line in text.split("\n"):
        _, height = cv2.getTextSize(line, LABEL_FONT, LABEL_SCALE, 1)[0]
        y += height
        _outlined_text(image, line, (3, y))
        y += 4


def _outlined_text(image: np.ndarray, text: str, origin: tuple[int, int]) -> None:
    x, y = origin
    # the outline is the text shifted by a pixel each way: a thicker stroke would also space
    # the letters wider, off the white ones
    for dx, dy in ((-1, -1), (-1, 1), (1, -1), (1, 1), (-1, 0), (1, 0), (0, -1), (0, 1)):
        cv2.putText(image, text, (x + dx, y + dy), LABEL_FONT, LABEL_SCALE, (0, 0, 0), 1,
                    cv2.LINE_AA)  # fmt: skip
    cv2.putText(image, text, (x, y), LABEL_FONT, LABEL_SCALE, (255, 255, 255), 1, cv2.LINE_AA)


def _placement_label(target: TargetPlacement | None) -> str:
    """A second label line for a randomly placed target: its place (cm) and yaw (degrees)."""
    if target is None:
        return ""
    place = f"{100 * target.x:+.0f},{100 * target.y:+.0f} cm"
    return f"\ntarget {place} {np.degrees(target.yaw):.0f} deg"


def preview_montage(dataset: Dataset, demos: int = 8, columns: int = 4, scale: int = 2):
    """First frames of up to ``demos`` demonstrations, each labelled with its demonstration and
    step index (and a randomly placed target's place), with the target pixel marked."""
    arrays = dataset.arrays
    tiles = []
    for demo in dataset.demo_slices()[:demos]:
        image = np.asarray(arrays[keys.IMAGE][demo.start])
        tile = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        index = int(arrays[keys.DEMO_INDEX][demo.start])
        draw_label(tile, f"demo {index}  step {arrays[keys.STEP_INDEX][demo.start]}"
                         + _placement_label(dataset.demos[index].target))  # fmt: skip
        draw_marker(tile, np.asarray(arrays[keys.TARGET_PIXEL][demo.start]), scale=scale)
        tiles.append(tile)
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)
