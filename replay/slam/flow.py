"""Frame-to-frame feature odometry: corners tracked by optical flow, solved by PnP RANSAC.

The dense registrations align surfaces and intensities as a whole; where the surfaces leave a
direction of motion almost unconstrained (a long corridor seen along its axis, a wall at a
slant) they slide along it, most of all on a turn, where the view changes fastest.  Texture
does not slide: RTAB-Map's default odometry (Odom/Strategy 0, frame-to-frame with GFTT corners)
tracks corners and solves the motion from their 3D positions in the previous frame.  Here that
is the fallback when every dense estimate of a frame was implausible: Shi–Tomasi corners of the
previous image, tracked into this one by pyramidal Lucas–Kanade (kept only where tracking back
returns within a pixel), lifted to 3D by the previous depth, and solved by PnP RANSAC.
"""

from __future__ import annotations

import cv2
import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import matrix_to_se2, se2_to_matrix
from replay.slam.threads import Worker, cores


def feature_motion(prev_gray: np.ndarray, prev_depth: np.ndarray, gray: np.ndarray, camera: PinholeCamera,
                   T_bc: np.ndarray, init: np.ndarray, max_corners: int, min_inliers: int,
                   reproj_error: float, holonomic: bool = True, win_size: int = 15,
                   max_level: int = 2, depth_edge: float = 0.0,
                   quality_level: float = 0.01) -> tuple[np.ndarray | None, int]:
    """Planar pose (4×4) of the current base_link in the previous one, or None.

    Args:
        prev_gray, gray: uint8 images of the previous and the current frame.
        prev_depth: metres (0: missing) of the previous frame.
        T_bc: the camera's optical frame in base_link.
        init: the predicted motion (4×4, planar), where the refinement starts.
        max_corners: corners detected in the previous image.
        min_inliers: inliers needed.
        reproj_error: reprojection threshold (px) of an inlier.
        holonomic: False for a differential drive: the step is an arc, solved for its forward
            part and its turn alone (y = x tan(yaw / 2)).
        win_size, max_level: the Lucas–Kanade window (px) and pyramid levels above the image.
        quality_level: the weakest corner detected, as a share of the strongest one's response.
        depth_edge: corners whose 5×5 neighbourhood's depths span more than this fraction of
            their own depth are left out (0: none).

    Returns:
        (transform or None, inliers).  PnP RANSAC picks the inliers; the motion itself is then
        solved in the floor plane (x, y, yaw): on points a few metres off, a small turn and a
        sideways step look alike to a 6-DoF solve, which trades one for the other and for
        motion the robot cannot make (up, down, tilting); three degrees of freedom cannot.
    """
    pts = cv2.goodFeaturesToTrack(prev_gray, maxCorners=max_corners, qualityLevel=quality_level, minDistance=5,
                                  blockSize=5)
    if pts is None or len(pts) < min_inliers:
        return None, 0
    nxt, st, back, st_b = track_both_ways(prev_gray, gray, pts, win_size, max_level)
    p0, p1 = pts.reshape(-1, 2), nxt.reshape(-1, 2)
    ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm(back.reshape(-1, 2) - p0, axis=1) < 1.0)
    h, w = prev_depth.shape
    u = np.clip(np.round(p0[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.round(p0[:, 1]).astype(int), 0, h - 1)
    z = prev_depth[v, u].astype(np.float64)
    ok &= np.isfinite(z) & (z > 0)
    if depth_edge > 0:
        # a corner where the depth jumps (an object's outline against the wall behind) is no
        # point in the world: its pixel moves with neither surface, and its depth is either's
        d = np.where(np.isfinite(prev_depth) & (prev_depth > 0), prev_depth, 0).astype(np.float32)
        k = np.ones((5, 5), np.uint8)
        hi = cv2.dilate(d, k)[v, u]
        lo = cv2.erode(np.where(d > 0, d, np.float32(1e6)), k)[v, u]
        ok &= (hi - lo) <= depth_edge * z
    ok &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
    if np.count_nonzero(ok) < min_inliers:
        return None, 0
    p0, p1, z = p0[ok].astype(np.float64), p1[ok].astype(np.float64), z[ok]
    obj = np.stack([(p0[:, 0] - camera.cx) * z / camera.fx, (p0[:, 1] - camera.cy) * z / camera.fy, z], axis=1)
    found, _, _, inliers = cv2.solvePnPRansac(obj, p1, camera.K, None, iterationsCount=100,
                                              reprojectionError=reproj_error, confidence=0.999,
                                              flags=cv2.SOLVEPNP_ITERATIVE)
    if not found or inliers is None or len(inliers) < min_inliers:
        return None, 0 if inliers is None else int(len(inliers))
    idx = inliers.ravel()
    base = obj[idx] @ T_bc[:3, :3].T + T_bc[:3, 3]        # the points in the previous base_link
    x = _planar_refine(base, p1[idx], camera, T_bc, matrix_to_se2(init), holonomic)
    n = int(np.count_nonzero(np.linalg.norm(_residuals(x, base, p1[idx], camera, T_bc), axis=1) <= reproj_error))
    if n < min_inliers:
        return None, n
    return se2_to_matrix(*x), n


def _track_both_ways(prev_gray: np.ndarray, gray: np.ndarray, pts: np.ndarray, win_size: int,
                     max_level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pyramidal Lucas–Kanade from ``prev_gray`` into ``gray`` and back: (tracked, status, tracked
    back, status back)."""
    win = (win_size, win_size)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, pts, np.empty_like(pts), winSize=win,
                                          maxLevel=max_level, criteria=crit)
    back, st_b, _ = cv2.calcOpticalFlowPyrLK(gray, prev_gray, nxt, np.empty_like(nxt), winSize=win,
                                             maxLevel=max_level, criteria=crit)
    return nxt, st, back, st_b


_CORNERS = Worker("vslam-corners")   # the second half's thread
_SPLIT_MIN = 64                      # fewer corners than this are tracked in one piece


def track_both_ways(prev_gray: np.ndarray, gray: np.ndarray, pts: np.ndarray, win_size: int,
                    max_level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_track_both_ways`, the corners' second half tracked on a second core where there is one.

    Lucas–Kanade tracks each corner on its own in the two images' pyramids, which depend on the
    images and the window alone, so the halves' results are those of one call, bit for bit
    (OpenCV runs one thread here, replay.slam.odometry.pin_threads; its call releases the GIL).
    The two directions are the largest part of the corners' step: at 160x120, 6.8 s of a 2400-frame
    replay of bench31/25 against 1.0 s for the PnP RANSAC (cProfile, tools/bench_slam_large.py's log)."""
    n = len(pts)
    if n < _SPLIT_MIN or cores() < 2:
        return _track_both_ways(prev_gray, gray, pts, win_size, max_level)
    k = n // 2
    later = _CORNERS.submit(_track_both_ways, prev_gray, gray, pts[k:], win_size, max_level)
    first = _track_both_ways(prev_gray, gray, pts[:k], win_size, max_level)
    second = later.result()
    return tuple(np.concatenate([a, b]) for a, b in zip(first, second))  # type: ignore[return-value]


def _project(x: np.ndarray, base: np.ndarray, camera: PinholeCamera, T_bc: np.ndarray) -> np.ndarray:
    """Pixels of base_link points of the previous frame, seen from the pose ``x`` (x, y, yaw)."""
    c, s = np.cos(x[2]), np.sin(x[2])
    dx, dy = base[:, 0] - x[0], base[:, 1] - x[1]
    cur = np.stack([c * dx + s * dy, -s * dx + c * dy, base[:, 2]], axis=1)
    R, t = T_bc[:3, :3], T_bc[:3, 3]
    opt = (cur - t) @ R                                    # into the optical frame: Rᵀ (p - t)
    zc = np.maximum(opt[:, 2], 1e-6)
    return np.stack([camera.fx * opt[:, 0] / zc + camera.cx, camera.fy * opt[:, 1] / zc + camera.cy], axis=1)


def _residuals(x, base, pixels, camera, T_bc) -> np.ndarray:
    return _project(x, base, camera, T_bc) - pixels


def _planar_refine(base: np.ndarray, pixels: np.ndarray, camera: PinholeCamera, T_bc: np.ndarray,
                   init: tuple[float, float, float], holonomic: bool = True, iterations: int = 10,
                   huber: float = 1.0) -> np.ndarray:
    """Gauss–Newton on (x, y, yaw), or on (x, yaw) along the arc, with Huber weights (px) and a
    numeric Jacobian; returns (x, y, yaw)."""
    def pose(p: np.ndarray) -> np.ndarray:
        return p if holonomic else np.array([p[0], p[0] * np.tan(0.5 * p[1]), p[1]])

    p = np.array(init if holonomic else (init[0], init[2]), dtype=np.float64)
    eps = 1e-5
    for _ in range(iterations):
        r = _residuals(pose(p), base, pixels, camera, T_bc).ravel()
        J = np.empty((len(r), len(p)))
        for k in range(len(p)):
            d = np.zeros(len(p))
            d[k] = eps
            J[:, k] = (_residuals(pose(p + d), base, pixels, camera, T_bc).ravel() - r) / eps
        a = np.abs(r)
        wts = np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-12))
        H = J.T @ (J * wts[:, None])
        g = J.T @ (wts * r)
        try:
            step = np.linalg.solve(H + 1e-9 * np.eye(len(p)), -g)
        except np.linalg.LinAlgError:
            break
        p = p + step
        if np.all(np.abs(step) < 1e-7):
            break
    return pose(p)
