"""The camera and view model every layer shares (docs/simulator.md "Views and camera").

MatterSim v0.1 as VNLA configures it: 12 headings 30 degrees apart (heading 0 = +y, clockwise)
times 3 elevations (-30, 0, +30 degrees) = 36 discrete views, ``view index = heading step + 12 *
elevation level``; a 640x480 image with a 60 degree vertical field of view. This is the view
layout of the ResNet feature TSV (36 rows per viewpoint), of the simulator's navigable lists and
of the synthetic world's features, and the frustum of the "labels in view" test.
"""

from __future__ import annotations

import math

import numpy as np

HEADING_COUNT = 12
ELEVATION_LEVELS = 3
NUM_VIEWS = HEADING_COUNT * ELEVATION_LEVELS
HEADING_STEP_DEG = 30.0
HEADING_INCREMENT = 2 * math.pi / HEADING_COUNT
ELEVATION_INCREMENT = math.pi / 6
ELEVATION_THRESHOLD = math.pi / 12  # |elevation| above this snaps to the up / down level
IMAGE_WIDTH, IMAGE_HEIGHT = 640, 480
VFOV_DEG = 60.0
VFOV = math.radians(VFOV_DEG)
TAN_HALF_VFOV = float(np.tan(np.radians(VFOV_DEG / 2)))
TAN_HALF_HFOV = TAN_HALF_VFOV * IMAGE_WIDTH / IMAGE_HEIGHT
MIN_DEPTH_M = 0.1  # nearer than this is not in view
VIEW_RANGE_M = 8.0  # an object farther than this does not count as "in view"


def view_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera forward, right and up unit vectors of the 36 views, each [36, 3]."""
    k = np.arange(NUM_VIEWS)
    heading = np.radians(HEADING_STEP_DEG * (k % HEADING_COUNT))
    elevation = np.radians(HEADING_STEP_DEG * (k // HEADING_COUNT - 1))
    forward = np.column_stack(
        [np.sin(heading) * np.cos(elevation), np.cos(heading) * np.cos(elevation), np.sin(elevation)]
    )
    right = np.column_stack([np.cos(heading), -np.sin(heading), np.zeros(NUM_VIEWS)])
    up = np.cross(right, forward)
    return forward, right, up


def in_frustum(depth: np.ndarray, across: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Whether points at camera coordinates (depth, across, high) are inside the view's frustum."""
    return (depth > MIN_DEPTH_M) & (np.abs(across) <= depth * TAN_HALF_HFOV) & (np.abs(high) <= depth * TAN_HALF_VFOV)
