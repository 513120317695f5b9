"""What a user reads off the figures: the sweep's contour plot in pixels, the inspect preview's
target marker and labels, and the filmstrip's step and distance labels."""

from __future__ import annotations

import numpy as np
import optuna
import pytest

from lit_attention import keys
from lit_attention.data.cache import open_dataset
from lit_attention.data.inspect import TARGET_MARKER_COLOUR, preview_montage
from lit_attention.eval.visualise import (
    SCALE,
    annotate_frames,
    filmstrip,
    frame_label,
    target_distance,
)
from lit_attention.runs.study import WINDOW_HEIGHTS, WINDOW_WIDTHS, Space, window_size
from lit_attention.runs.sweeps import _plots, contour_figure
from lit_attention.sim.scenes import get_scene

LABEL_CORNER = (24, 120)  # rows and columns of a 2x frame that a label may cover


def _window_study(trials: int = 8) -> optuna.Study:
    study = optuna.create_study()
    rng = np.random.default_rng(0)
    unit = optuna.distributions.FloatDistribution(0.0, 1.0)
    for width, height in rng.uniform(0, 1, (trials, 2)):
        study.add_trial(
            optuna.trial.create_trial(
                params={"width_offset": width, "height_offset": height},
                distributions={"width_offset": unit, "height_offset": unit},
                value=float((width - 0.2) ** 2 + (height - 0.4) ** 2),
            )
        )
    return study


def _in_pixels(axis, ticks: np.ndarray) -> tuple[str, np.ndarray]:
    """The parameter an axis shows and offsets on it as pixels, read off its tick labels."""
    kind = "width" if "width" in axis.get_label_text() else "height"
    low, high = WINDOW_WIDTHS if kind == "width" else WINDOW_HEIGHTS
    positions = axis.get_ticklocs()
    labels = [float(t.get_text()) for t in axis.get_ticklabels()]
    np.testing.assert_allclose(labels, low + positions * (high - low), atol=1e-9)
    return kind, low + ticks * (high - low)


@pytest.mark.filterwarnings("ignore::optuna.exceptions.ExperimentalWarning")
def test_the_window_sweeps_contour_plot_is_in_pixels_of_the_image(tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.collections import PathCollection

    study = _window_study()
    figure = contour_figure(study)
    axes = figure.axes[0]
    assert {axes.get_xlabel(), axes.get_ylabel()} == {"window width (px)", "window height (px)"}
    (points,) = [c for c in axes.collections
                 if isinstance(c, PathCollection) and len(c.get_offsets())]  # fmt: skip
    x_kind, x_pixels = _in_pixels(axes.xaxis, points.get_offsets()[:, 0])
    y_kind, y_pixels = _in_pixels(axes.yaxis, points.get_offsets()[:, 1])
    windows = {window_size(t.params["width_offset"], t.params["height_offset"])
               for t in study.trials}  # fmt: skip
    read = {(round(w), round(h)) for w, h in zip(
        *((x_pixels, y_pixels) if x_kind == "width" else (y_pixels, x_pixels)), strict=True
    )}  # fmt: skip
    assert {x_kind, y_kind} == {"width", "height"} and read == windows  # each trial's window
    plt.close(figure)
    _plots(study, Space("window-size"), tmp_path)
    assert (tmp_path / "contour.png").is_file()


def _tile(montage: np.ndarray, index: int, shape: tuple[int, ...], columns: int = 4):
    height, width = shape[:2]
    row, column = divmod(index, columns)
    return montage[row * height : (row + 1) * height, column * width : (column + 1) * width]


def test_the_preview_marks_each_target_in_a_colour_no_scene_object_has(tiny_dataset):
    import cv2

    dataset = open_dataset(tiny_dataset)
    images = np.asarray(dataset.arrays[keys.IMAGE])
    nearest = np.linalg.norm(images.reshape(-1, 3) - np.array(TARGET_MARKER_COLOUR), axis=1)
    assert nearest.min() > 100  # far from every scene colour (the former green: 86 here)
    montage = preview_montage(dataset, demos=8, columns=4, scale=2)
    marked, corners = 0, []
    for index, demo in enumerate(dataset.demo_slices()[:8]):
        plain = cv2.resize(images[demo.start], None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
        tile = _tile(montage, index, plain.shape)
        marker = (tile == TARGET_MARKER_COLOUR).all(axis=-1)
        pixel = np.asarray(dataset.arrays[keys.TARGET_PIXEL][demo.start]) * 2
        rows, columns = np.nonzero(marker)
        if (pixel >= 0).all() and (pixel < plain.shape[1::-1]).all():
            assert marker.any()  # the marker is drawn over the label, in full
            assert np.abs(columns - pixel[0]).max() <= 7 and np.abs(rows - pixel[1]).max() <= 7
            marked += 1
        else:
            assert not marker.any()
        changed = (tile != plain).any(axis=-1) & ~marker
        assert changed[: LABEL_CORNER[0], : LABEL_CORNER[1]].any()  # "demo N  step 0"
        changed[: LABEL_CORNER[0], : LABEL_CORNER[1]] = False
        assert not changed.any()  # the label stays in its corner
        corners.append((tile != plain).any(axis=-1)[: LABEL_CORNER[0], : LABEL_CORNER[1]])
    assert marked >= 6
    assert not np.array_equal(corners[0], corners[1])  # "demo 0" and "demo 1"


def _observations(dataset, demo: int = 0) -> list[dict]:
    wanted = (keys.IMAGE, keys.TARGET_PIXEL, keys.RELATIVE_POSE, keys.CAMERA_POSE)
    rows = dataset.demo_slices()[demo]
    return [{key: dataset.arrays[key][i] for key in wanted} for i in range(rows.start, rows.stop)]


def test_the_distance_on_a_frame_is_the_cameras_to_the_target_point(tiny_dataset):
    dataset = open_dataset(tiny_dataset)
    target = get_scene(dataset.scene).target_point()
    observations = _observations(dataset, 3)
    expected = [np.linalg.norm(o[keys.CAMERA_POSE][:3] - target) for o in observations]
    read = [target_distance(o) for o in observations]
    np.testing.assert_allclose(read, expected, atol=1e-5)
    assert frame_label(4, observations[4]) == f"step 4  {100 * expected[4]:.1f} cm"
    without_pose = {k: v for k, v in observations[4].items() if k != keys.CAMERA_POSE}
    assert target_distance(without_pose) is None and frame_label(4, without_pose) == "step 4"


def test_each_filmstrip_frame_is_labelled_with_its_step_and_distance(tiny_dataset):
    observations = _observations(open_dataset(tiny_dataset))
    labelled, plain = annotate_frames(observations), annotate_frames(observations, labels=False)
    height, width = plain[0].shape[:2]
    assert (height, width) == tuple(SCALE * np.array(observations[0][keys.IMAGE].shape[:2]))
    corners = []
    for with_label, without in zip(labelled, plain, strict=True):
        changed = (with_label != without).any(axis=-1)
        assert changed.any() and not changed[LABEL_CORNER[0] :].any()
        assert not changed[:, LABEL_CORNER[1] :].any()
        corners.append(with_label[: LABEL_CORNER[0], : LABEL_CORNER[1]])
    assert not np.array_equal(corners[1], corners[2])  # "step 1" and "step 2"
    strip, bare = filmstrip(labelled), filmstrip(plain)
    assert strip.shape == bare.shape == (height, 8 * width, 3)
    for i in range(8):  # every frame of the strip carries its label
        frame = (strip != bare)[:, i * width : (i + 1) * width].any(axis=-1)
        assert frame[: LABEL_CORNER[0], : LABEL_CORNER[1]].any()
