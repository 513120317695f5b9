"""Pictures of rollouts: frames with the window box and target marked and their step and
distance to the target written on them, filmstrips, GIFs and the success-versus-threshold
figure."""

from __future__ import annotations

import io
from collections.abc import Sequence

import cv2
import numpy as np

from lit_attention import keys
from lit_attention.data.inspect import draw_label, draw_marker
from lit_attention.policy import Gaze, ShowsGaze
from lit_attention.sim.camera_robot import euler_to_matrix
from lit_attention.sim.scenes import TARGET_POINT_HEIGHT

SCALE = 2


def overlay_attention(
    frame: np.ndarray, weights: np.ndarray, threshold: float | None = None
) -> np.ndarray:
    """``frame`` with an attention map ``(h, w)`` upsampled over it as a heat map (thesis
    fig. 7.2), scaled to its largest weight; with ``threshold`` (a mask in [0, 1]) the region
    above it is outlined instead of rescaled (fig. 7.3)."""
    height, width = frame.shape[:2]
    weights = np.asarray(weights, dtype=np.float32)
    upsampled = cv2.resize(weights, (width, height), interpolation=cv2.INTER_LINEAR)
    level = upsampled if threshold is not None else upsampled / max(float(upsampled.max()), 1e-8)
    level = np.clip(level, 0.0, 1.0)
    heat = cv2.applyColorMap((level * 255).astype(np.uint8), cv2.COLORMAP_JET)[..., ::-1]
    alpha = 0.6 * level[..., None]  # unattended pixels keep the scene visible
    blended = (frame * (1 - alpha) + heat * alpha).round().astype(np.uint8)
    if threshold is not None:
        region = (upsampled > threshold).astype(np.uint8)
        contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(blended, contours, -1, (255, 255, 255), 1)
    return blended


def target_distance(observation: dict) -> float | None:
    """Distance (m) from the camera to the target point, which success is judged on (the
    target's centre raised by ``TARGET_POINT_HEIGHT`` in the world), from the target's pose in
    the camera frame and the camera's orientation; ``None`` without either."""
    if keys.RELATIVE_POSE not in observation or keys.CAMERA_POSE not in observation:
        return None
    relative = np.asarray(observation[keys.RELATIVE_POSE], dtype=np.float64)[:3]
    rotation = euler_to_matrix(np.asarray(observation[keys.CAMERA_POSE], dtype=np.float64)[3:])
    return float(np.linalg.norm(rotation @ relative + np.array([0.0, 0.0, TARGET_POINT_HEIGHT])))


def frame_label(step: int, observation: dict, distance: float | None = None) -> str:
    """``step 12  4.3 cm``: the step and the distance to the target, where it is known
    (``distance``: the episode's own, else the reaching camera's from the observation)."""
    distance = target_distance(observation) if distance is None else distance
    return f"step {step}" if distance is None else f"step {step}  {100 * distance:.1f} cm"


def annotate_frames(
    observations: Sequence[dict],
    gazes: Sequence[Gaze | None] | None = None,
    labels: bool = True,
    distances: Sequence[float] | None = None,
) -> list[np.ndarray]:
    """Upscaled frames with the target pixel marked and, where ``gazes[t]`` says, the window
    the policy read drawn or the attention map it weighted frame ``t`` with overlaid. With
    ``labels`` frame ``t`` is labelled with its step (``observations[t]`` comes after ``t``
    actions) and its distance to the target: ``distances[t]`` where the episode recorded
    them (the environment's own distance: the disc's, for disc insertion)."""
    frames = []
    for step, obs in enumerate(observations):
        distance = distances[step] if distances is not None and step < len(distances) else None
        image = np.asarray(obs[keys.IMAGE])
        frame = cv2.resize(image, None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_NEAREST)
        gaze = gazes[step] if gazes is not None and step < len(gazes) else None
        if gaze is not None and gaze.attention is not None:
            frame = overlay_attention(frame, gaze.attention, gaze.threshold)
        if labels:  # before the marks, which stay on top of it
            draw_label(frame, frame_label(step, obs, distance))
        draw_marker(frame, np.asarray(obs[keys.TARGET_PIXEL], dtype=np.float64), scale=SCALE)
        if gaze is not None and gaze.box is not None:
            x0, y0, x1, y1 = (np.asarray(gaze.box, dtype=np.float64) * SCALE).astype(int)
            cv2.rectangle(frame, (x0, y0), (x1 - 1, y1 - 1), (255, 255, 0), 1)
        frames.append(frame)
    return frames


def policy_frames(
    policy, observations: Sequence[dict], distances: Sequence[float] | None = None
) -> list[np.ndarray]:
    """:func:`annotate_frames` of the episode ``policy`` just ran, with where it looked at
    each step when it can say so (:class:`~lit_attention.policy.ShowsGaze`) and the
    episode's distances (its :class:`~lit_attention.eval.metrics.EpisodeResult`'s)."""
    gazes = policy.gazes(observations) if isinstance(policy, ShowsGaze) else None
    return annotate_frames(observations, gazes, distances=distances)


def filmstrip(frames: list[np.ndarray], count: int = 8) -> np.ndarray:
    """``count`` evenly spaced frames side by side, the first and the last among them (the
    frames of :func:`policy_frames` carry their step and distance to the target)."""
    picks = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    return np.concatenate([frames[i] for i in picks], axis=1)


def gif_bytes(frames: list[np.ndarray], duration_ms: int = 200) -> bytes:
    """The frames encoded as an animated GIF."""
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:],
                   duration=duration_ms, loop=0)  # fmt: skip
    return buffer.getvalue()


def add_animation(writer, tag: str, frames: list[np.ndarray], step: int) -> bytes:
    """Log an animated GIF to a TensorBoard ``SummaryWriter`` (shown in the Images tab, which
    plays GIFs; ``add_video`` would need moviepy). Returns the GIF bytes."""
    from tensorboard.compat.proto.summary_pb2 import Summary

    encoded = gif_bytes(frames)
    height, width = frames[0].shape[:2]
    image = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=encoded)
    file_writer = writer._get_file_writer()
    if file_writer is not None:  # None for Lightning's DummyLogger (fast_dev_run)
        file_writer.add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
    return encoded


def threshold_figure(summary: dict):
    """Matplotlib figure of success rate against the distance threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = summary["threshold_curve"]
    thresholds = [float(t) * 100 for t in curve]
    figure, axis = plt.subplots(figsize=(5, 3.5))
    axis.plot(thresholds, [100 * v for v in curve.values()])
    if summary["success_threshold_m"] is not None:  # the task's own rule, where it is one
        axis.axvline(summary["success_threshold_m"] * 100, color="grey", linestyle=":")
    axis.set_xlabel("distance threshold (cm)")
    axis.set_ylabel("success rate (%)")
    axis.set_ylim(0, 100)
    axis.grid(alpha=0.3)
    figure.tight_layout()
    return figure


def keypoint_tracks(image: np.ndarray, tracks: np.ndarray, scale: int = 4) -> np.ndarray:
    """A frame (uint8 ``(H, W, 3)``) upscaled by ``scale`` with keypoint tracks drawn on it
    (thesis fig. 6.1): ``tracks`` ``(K, T, 2)`` pixels of that image; each track goes from red
    at its first frame to green at its last, and ends in a cross."""
    frame = cv2.resize(np.asarray(image), None, fx=scale, fy=scale,
                       interpolation=cv2.INTER_NEAREST)  # fmt: skip
    for track in np.asarray(tracks, dtype=np.float64):
        points = (track * scale).round().astype(int)
        steps = max(1, len(points) - 1)
        for t, (start, end) in enumerate(zip(points[:-1], points[1:], strict=True)):
            colour = (int(255 * (1 - t / steps)), int(255 * t / steps), 0)
            cv2.line(frame, tuple(start), tuple(end), colour, 1, cv2.LINE_AA)
        draw_marker(frame, track[-1], colour=(0, 255, 0), scale=scale)
    return frame
