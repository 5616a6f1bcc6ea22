"""Where each visible robot pixel moves in the image when the joints move: the flow behind motion blur.

A pixel's 3-D point comes from the depth of the segmentation pass; it is carried rigidly with the body of
the geom it shows from pose ``q`` to pose ``q2`` and projected again, which gives its image displacement.
Scene pixels do not move (a static camera). :func:`spread_flow` gives background pixels next to the robot the
flow of the nearest robot pixel, so a blur that gathers along the flow smears the robot over the background
too, as a moving arm does in a real exposure.
"""

from __future__ import annotations

import math

import cv2
import mujoco
import numpy as np


def _intrinsics(width: int, height: int, fovy_deg: float) -> tuple[float, float, float]:
    f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
    return f, width / 2.0, height / 2.0


def pixel_flow(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    geom_id: np.ndarray,
    depth: np.ndarray,
    movable: np.ndarray,
    camera: tuple[np.ndarray, np.ndarray, float],
    q: np.ndarray,
    q2: np.ndarray,
) -> np.ndarray:
    """(H, W, 2) float32 image motion (dx, dy) in pixels of every visible moving pixel from ``q`` to ``q2``.

    Args:
        model, data: the scene's model and data (``data`` is left posed at ``q``).
        geom_id: (H, W) int32 geom per pixel (-1: nothing); depth: (H, W) float32 z-depth in metres.
        movable: (ngeom,) bool, the robot's moving geoms.
        camera: (position (3,), camera-to-world rotation (3, 3), OpenGL axes, vertical fov in degrees).
        q, q2: joint positions (qpos) at the start and the end of the motion.
    """
    h, w = geom_id.shape
    flow = np.zeros((h, w, 2), np.float32)
    sel = (geom_id >= 0) & movable[np.maximum(geom_id, 0)] & np.isfinite(depth)
    if not sel.any():
        return flow
    pos, rot, fovy = camera
    f, cx, cy = _intrinsics(w, h, fovy)
    v, u = np.nonzero(sel)
    d = depth[sel].astype(np.float64)
    p_cam = np.stack([(u + 0.5 - cx) / f * d, -(v + 0.5 - cy) / f * d, -d], axis=1)
    p = p_cam @ rot.T + pos
    body = model.geom_bodyid[geom_id[sel]]
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    x1, r1 = data.xpos[body].copy(), data.xmat[body].reshape(-1, 3, 3).copy()
    local = np.einsum("nji,nj->ni", r1, p - x1)
    data.qpos[:] = q2
    mujoco.mj_kinematics(model, data)
    p2 = np.einsum("nij,nj->ni", data.xmat[body].reshape(-1, 3, 3), local) + data.xpos[body]
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    c2 = (p2 - pos) @ rot
    z = np.maximum(-c2[:, 2], 1e-6)
    u2 = cx + f * c2[:, 0] / z - 0.5
    v2 = cy - f * c2[:, 1] / z - 0.5
    flow[v, u, 0] = u2 - u
    flow[v, u, 1] = v2 - v
    return flow


def spread_flow(flow: np.ndarray, robot: np.ndarray) -> np.ndarray:
    """(H, W, 2): ``flow`` with every non-robot pixel within reach given its nearest robot pixel's flow.

    "Within reach": closer to that robot pixel than its flow is long, so the smear stays where the robot
    passed during the exposure. Only the robot's bounding box grown by the longest flow can be reached, so
    the distance transform runs on that window (the robot is a small part of a frame).
    """
    if not robot.any():
        return flow
    h, w = robot.shape
    rows, cols = np.flatnonzero(robot.any(axis=1)), np.flatnonzero(robot.any(axis=0))
    # Lengths as x * x + y * y written out: the same float32 values as a sum over the last axis, which numpy
    # makes slow for an axis of two.
    moving = flow[robot]
    longest = float(np.sqrt((moving[:, 0] * moving[:, 0] + moving[:, 1] * moving[:, 1]).max()))
    pad = int(np.ceil(longest)) + 2
    r0, r1 = max(0, rows[0] - pad), min(h, rows[-1] + 1 + pad)
    c0, c1 = max(0, cols[0] - pad), min(w, cols[-1] + 1 + pad)
    win_robot, win_flow = robot[r0:r1, c0:c1], flow[r0:r1, c0:c1]
    src = (~win_robot).astype(np.uint8)
    dist, labels = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    # Labels number the zero pixels of ``src`` (robot pixels) in scan order, starting at 1.
    order = np.zeros(labels.max() + 1, np.int64)
    zero_y, zero_x = np.nonzero(src == 0)
    order[labels[zero_y, zero_x]] = zero_y * win_robot.shape[1] + zero_x
    nearest = order[labels].reshape(-1)
    near = win_flow.reshape(-1, 2)[nearest].reshape(win_flow.shape)
    reach = np.sqrt(near[..., 0] * near[..., 0] + near[..., 1] * near[..., 1]) >= dist
    near[~(win_robot | reach)] = 0.0
    out = np.zeros_like(flow, dtype=np.float32)
    out[r0:r1, c0:c1] = near
    return out
