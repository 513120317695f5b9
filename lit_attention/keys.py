"""Dict keys shared by simulator observations, dataset arrays and training batches.

Every observation (from :mod:`lit_attention.sim.env`) and every batch (from ``datamodules``)
is a plain ``dict`` whose keys are defined here, once. Shape conventions:

- images from the simulator and the cache: ``uint8`` ``(H, W, 3)`` (or ``(N, H, W, 3)``);
- network inputs: ``float32`` ``(B, C, H, W)`` in ``[-1, 1]``;
- actions: ``float32`` ``(6,)`` = ``[vx, vy, vz, rx, ry, rz]`` in the world frame
  (m/s and rad/s, applied for one 50 ms step);
- poses: ``float32`` ``(6,)`` = ``[x, y, z, roll, pitch, yaw]``;
- pixels: ``float32`` ``(2,)`` = ``(x, y)`` in image pixels of the stored image, where pixel
  ``(i, j)`` covers ``[i, i + 1) x [j, j + 1)``.
"""

from typing import Final

IMAGE: Final = "image"
"""Raw camera image, uint8 (H, W, 3)."""
ACTION: Final = "action"
"""Expert (or predicted) action, float32 (6,)."""
TARGET_PIXEL: Final = "target_pixel"
"""Projection of the target object's centre, float32 (2,) as (x, y) pixels (privileged)."""
RELATIVE_POSE: Final = "relative_pose"
"""Target object pose in the camera frame, float32 (6,) (privileged)."""
CAMERA_POSE: Final = "camera_pose"
"""Camera pose in the world frame, float32 (6,)."""
TARGET_POINT: Final = "target_point"
"""The expert's goal in the world frame, float32 (3,): an observation key only (privileged:
the analytic expert reads it, no policy does; with random target placement it moves)."""
TARGET_MASK: Final = "target_mask"
"""The target object's pixels in the image, bool (H, W), from the renderer's segmentation
buffer: an observation key only, asked for by grounding metrics (no policy reads it)."""
DEMO_INDEX: Final = "demo_index"
"""Index of the demonstration a sample belongs to, int32."""
STEP_INDEX: Final = "step_index"
"""Index of the sample inside its demonstration, int32."""
IS_BACKTRACK: Final = "is_backtrack"
"""Whether the sample was recorded after the push past the target, bool."""

ACTION_COMPONENTS: Final = ("vx", "vy", "vz", "rx", "ry", "rz")
"""Names of the six action components: world-frame velocity, then Euler rate."""

# Network-side keys (batches built by the datamodules and by ``Policy.act``).
INPUT: Final = "input"
"""Preprocessed network input, float32 (B, C, H, W) in [-1, 1]."""
WINDOW_BOX: Final = "window_box"
"""The window's box: (x0, y0, x1, y1) pixels of the full image, float32 (B, 4)."""
MASK: Final = "mask"
"""Valid-step mask for padded sequences, bool (B, T)."""
PREVIOUS_FRAME: Final = "previous_frame"
"""Batch position of each frame's predecessor in its demonstration, int64 (B,): the frame
itself at the demonstration's start, -1 when the predecessor is not in the batch."""
NEXT_FRAME: Final = "next_frame"
"""Batch position of each frame's successor, int64 (B,), as ``PREVIOUS_FRAME``."""
NEAR_TARGET: Final = "near_target"
"""Whether the camera is inside the expert's slow-down radius of the target, bool (B,):
privileged, for the per-distance validation errors only; no policy reads it."""

# Names of the per-sample arrays stored in a dataset cache, in manifest order.
SAMPLE_ARRAYS: Final = (
    IMAGE,
    ACTION,
    DEMO_INDEX,
    STEP_INDEX,
    IS_BACKTRACK,
    RELATIVE_POSE,
    TARGET_PIXEL,
    CAMERA_POSE,
)
