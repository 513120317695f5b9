"""Where a DSAE's keypoints track the target: their pixel error by the camera's distance to it.

Thesis table 6.1 scores a DSAE by its one keypoint closest to the target pixel on average over
a split. As the camera approaches, the target grows from a few pixels to most of the frame, so
a keypoint may follow it over one range of distances and not another. This prints, for the
three keypoints with the smallest mean error over the validation block, their mean error in
each band of camera-to-target distance, and per band the error of the closest keypoint frame
by frame (any keypoint):

    python docs/keypoint_bands.py --ckpt DSAE.ckpt --data data/scene1-placed [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from lit_attention import keys
from lit_attention.data.cache import open_dataset
from lit_attention.data.inspect import DISTANCE_BANDS
from lit_attention.data.splits import TRAIN_BLOCK, split_demos
from lit_attention.nn.dsae import keypoint_pixels
from lit_attention.nn.frozen import DSAE_INPUT, dsae_latents, load_dsae_encoder

BANDS_M = tuple(zip(DISTANCE_BANDS[:-1], DISTANCE_BANDS[1:], strict=True))  # inspect's bands
SHOWN = 3  # keypoints listed, as in the thesis's keypoint-tracks figure (fig. 6.1)


def keypoint_errors(ckpt: str, data: str) -> tuple[np.ndarray, np.ndarray]:
    """Per validation frame: every keypoint's pixel distance to the target pixel ``(N, k)``
    and the camera's distance to the target centre ``(N,)`` in metres."""
    encoder = load_dsae_encoder(ckpt, option="--ckpt")
    dataset = open_dataset(data)
    _, val_demos, _ = split_demos(dataset.base_demos, TRAIN_BLOCK)
    slices = dataset.demo_slices()
    rows = np.concatenate([np.arange(slices[i].start, slices[i].stop) for i in val_demos])
    relative = np.asarray(dataset.arrays[keys.RELATIVE_POSE])[rows]
    images = np.asarray(dataset.arrays[keys.IMAGE])[rows]
    latents = dsae_latents(encoder, images)  # resized to the DSAE's 128x96 input
    pixels = keypoint_pixels(latents, DSAE_INPUT.width, DSAE_INPUT.height).numpy()
    to_input = np.array([DSAE_INPUT.width / images.shape[2], DSAE_INPUT.height / images.shape[1]])
    target = np.asarray(dataset.arrays[keys.TARGET_PIXEL])[rows] * to_input
    errors = np.linalg.norm(pixels - target[:, None, :], axis=-1)
    visible = np.isfinite(errors).all(axis=1)  # the target may be behind the camera
    return errors[visible], np.linalg.norm(relative[visible, :3], axis=1)


def band_table(errors: np.ndarray, distances: np.ndarray) -> dict:
    """The best keypoints' mean error per band, and per band the closest keypoint's."""
    best = np.argsort(errors.mean(axis=0))[:SHOWN]
    masks = [(distances >= low) & (distances < high) for low, high in BANDS_M]
    return {
        "frames": [int(m.sum()) for m in masks],
        "keypoints": {
            int(k): {
                "mean": float(errors[:, k].mean()),
                "by_band": [float(errors[m, k].mean()) if m.any() else None for m in masks],
            }
            for k in best
        },  # fmt: skip
        "closest_any": [float(errors[m].min(axis=1).mean()) if m.any() else None for m in masks],
    }


def _band_label(low: float, high: float) -> str:
    return f"> {100 * low:g} cm" if np.isinf(high) else f"{100 * low:g}-{100 * high:g} cm"


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", required=True, help="a DSAE checkpoint")
    parser.add_argument("--data", required=True, help="the dataset whose validation block to use")
    parser.add_argument("--json", action="store_true", help="also print the table as JSON")
    args = parser.parse_args()
    torch.set_num_threads(1)
    table = band_table(*keypoint_errors(args.ckpt, args.data))
    print("| keypoint | mean (px) | " + " | ".join(_band_label(*b) for b in BANDS_M) + " |")
    print("|---|---|" + "---|" * len(BANDS_M))
    print("| frames | | " + " | ".join(str(n) for n in table["frames"]) + " |")
    for k, row in table["keypoints"].items():
        print(f"| {k} | {row['mean']:.1f} | " + " | ".join(map(_cell, row["by_band"])) + " |")
    closest = " | ".join(map(_cell, table["closest_any"]))
    print(f"| closest of all, frame by frame | | {closest} |")
    if args.json:
        print(json.dumps({"ckpt": args.ckpt, "data": args.data, **table}))


if __name__ == "__main__":
    main()
