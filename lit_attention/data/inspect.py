"""Summaries and preview montages of a dataset cache (``lit-attention inspect``)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from lit_attention import keys
from lit_attention.data.cache import Dataset, atomic_write_bytes

ACTION_NAMES = ("vx", "vy", "vz", "rx", "ry", "rz")


def summarise(dataset: Dataset) -> dict:
    """Counts, demonstration lengths and per-component action statistics."""
    lengths = np.array([s.stop - s.start for s in dataset.demo_slices()])
    actions = np.asarray(dataset.arrays[keys.ACTION], dtype=np.float64)
    counts = dataset.manifest["counts"]
    return {
        "root": str(dataset.root),
        "scene": dataset.scene,
        "distractors": dataset.manifest["generator"]["distractors"],
        "image_size": list(dataset.image_size),
        "demos": dataset.num_demos,
        "samples": len(dataset),
        "backtrack_samples": int(np.asarray(dataset.arrays[keys.IS_BACKTRACK]).sum()),
        "test_trajectories": len(dataset.test_trajectories),
        "mean_demo_length": float(lengths.mean()),
        "mean_steps_to_arrival": counts["mean_steps_to_arrival"],
        "actions": {
            name: {
                "mean": float(actions[:, i].mean()),
                "std": float(actions[:, i].std()),
                "min": float(actions[:, i].min()),
                "max": float(actions[:, i].max()),
            }
            for i, name in enumerate(ACTION_NAMES)
        },
    }


def format_summary(summary: dict) -> str:
    lines = [
        f"dataset        {summary['root']}",
        f"scene          {summary['scene']} (distractors: {summary['distractors']})",
        f"images         {summary['samples']} at {summary['image_size'][0]}x"
        f"{summary['image_size'][1]} ({summary['backtrack_samples']} backtrack)",
        f"demos          {summary['demos']}, mean length {summary['mean_demo_length']:.1f} "
        f"samples, mean {summary['mean_steps_to_arrival']:.1f} steps to arrival",
        f"test episodes  {summary['test_trajectories']}",
        "actions        mean     std      min      max",
    ]
    for name, stats in summary["actions"].items():
        lines.append(
            f"  {name:<12} {stats['mean']:+.3f}  {stats['std']:.3f}   "
            f"{stats['min']:+.3f}   {stats['max']:+.3f}"
        )
    return "\n".join(lines)


def draw_marker(image: np.ndarray, pixel: np.ndarray, colour=(0, 255, 0), scale: int = 1) -> None:
    """Draw a cross at a ``(x, y)`` pixel in place (RGB image, already upscaled by ``scale``)."""
    if not np.all(np.isfinite(pixel)):
        return
    centre = (int(pixel[0] * scale), int(pixel[1] * scale))
    cv2.drawMarker(image, centre, colour, cv2.MARKER_CROSS, markerSize=6 * scale, thickness=1)


def preview_montage(dataset: Dataset, demos: int = 8, columns: int = 4, scale: int = 2):
    """First frames of up to ``demos`` demonstrations with the target pixel marked."""
    slices = dataset.demo_slices()[:demos]
    tiles = []
    for demo in slices:
        image = np.asarray(dataset.arrays[keys.IMAGE][demo.start])
        tile = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        draw_marker(tile, np.asarray(dataset.arrays[keys.TARGET_PIXEL][demo.start]), scale=scale)
        tiles.append(tile)
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)


def write_png(path: str | Path, image_rgb: np.ndarray) -> None:
    """Encode and write an RGB image atomically."""
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(image_rgb[:, :, ::-1]))
    if not ok:
        raise RuntimeError(f"could not encode {path} as PNG")
    atomic_write_bytes(Path(path), encoded.tobytes())
