"""Rigid transforms and the robot's frames (REP 103/105: map → odom → base_link → camera)."""

from __future__ import annotations

import math

import numpy as np


def se2_to_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """4×4 homogeneous transform of a planar pose (z = 0)."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


def matrix_to_se2(T: np.ndarray) -> tuple[float, float, float]:
    """Planar part (x, y, yaw) of a 4×4 transform."""
    return float(T[0, 3]), float(T[1, 3]), float(math.atan2(T[1, 0], T[0, 0]))


def planar_delta(T: np.ndarray) -> tuple[float, float]:
    """(translation m, |rotation| rad) of a planar transform."""
    x, y, yaw = matrix_to_se2(T)
    return math.hypot(x, y), abs(yaw)


def delta_between(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """``planar_delta(inv(A) @ B)`` for planar transforms, in closed form.

    SLAM's tests on motions (plausibility, keyframe distances, loop and relocalisation
    gates) call this a few dozen times a frame; a 4×4 LU inverse each time cost more
    than the rest of the test.
    """
    ca, sa, cb, sb = float(A[0, 0]), float(A[1, 0]), float(B[0, 0]), float(B[1, 0])
    ex, ey = float(B[0, 3] - A[0, 3]), float(B[1, 3] - A[1, 3])
    return (math.hypot(ca * ex + sa * ey, ca * ey - sa * ex),
            abs(math.atan2(ca * sb - sa * cb, ca * cb + sa * sb)))


def base_to_camera_optical(mount_height: float) -> np.ndarray:
    """Transform of the camera's optical frame in base_link.

    base_link: x forward, y left, z up, on the floor.  Optical frame: z forward,
    x right, y down, ``mount_height`` above the floor.
    """
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T[2, 3] = mount_height
    return T


def wrap_angle(a: float) -> float:
    """Angle wrapped to (-π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


def quaternion_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a rotation matrix, w >= 0."""
    m = np.asarray(R, dtype=float)[:3, :3]
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    # plain floats: a numpy norm releases the GIL for BLAS, and the log writer's thread
    # then holds the recorder up for a switch interval on every pose it logs
    x, y, z, w = float(x), float(y), float(z), float(w)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return x, y, z, w


def matrix_from_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3×3 rotation matrix of an (x, y, z, w) quaternion."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def offset_along(T: np.ndarray, ref: np.ndarray, u: tuple[float, float]) -> float:
    """How far (m) the position of pose ``T`` lies beyond that of ``ref`` along the unit
    direction ``u`` (x, y)."""
    return (T[0, 3] - ref[0, 3]) * u[0] + (T[1, 3] - ref[1, 3]) * u[1]


def shifted_along(T: np.ndarray, u: tuple[float, float], d: float) -> np.ndarray:
    """Pose ``T`` with its position moved back by ``d`` along the unit direction ``u``: the rest
    (the turn, the position across ``u``) as it was."""
    T = T.copy()
    T[0, 3] -= d * u[0]
    T[1, 3] -= d * u[1]
    return T


def turned(R: np.ndarray, u: tuple[float, float], inverse: bool = False) -> tuple[float, float]:
    """The planar direction ``u`` rotated by the 2x2 rotation ``R`` (by its inverse with ``inverse``)."""
    if inverse:
        return float(R[0, 0] * u[0] + R[1, 0] * u[1]), float(R[0, 1] * u[0] + R[1, 1] * u[1])
    return float(R[0, 0] * u[0] + R[0, 1] * u[1]), float(R[1, 0] * u[0] + R[1, 1] * u[1])
