"""Appearance: ORB features with 3D points from depth, matched and solved by PnP (OpenCV)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from replay.camera import PinholeCamera


@dataclass
class Features:
    """ORB keypoints of one image; ``points`` are their 3D positions in the optical frame (NaN: no depth)."""

    pixels: np.ndarray        # (N, 2) float32
    descriptors: np.ndarray   # (N, 32) uint8
    points: np.ndarray        # (N, 3) float32


def extract(orb: cv2.ORB, rgb: np.ndarray, depth: np.ndarray, camera: PinholeCamera) -> Features:
    """ORB features of an RGB-D image; each keypoint takes the depth of its pixel."""
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    kps, desc = orb.detectAndCompute(gray, None)
    if desc is None or not kps:
        return Features(np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8), np.zeros((0, 3), np.float32))
    px = np.array([k.pt for k in kps], dtype=np.float32)
    u = np.clip(np.round(px[:, 0]).astype(int), 0, camera.width - 1)
    v = np.clip(np.round(px[:, 1]).astype(int), 0, camera.height - 1)
    z = depth[v, u].astype(np.float32)
    pts = np.stack([(px[:, 0] - camera.cx) * z / camera.fx, (px[:, 1] - camera.cy) * z / camera.fy, z], axis=1)
    pts[z <= 0] = np.nan
    return Features(px, desc, pts.astype(np.float32))


def match(matcher: cv2.BFMatcher, query: Features, train: Features) -> list[tuple[int, int]]:
    """Cross-checked Hamming matches (query index, train index), in a deterministic order."""
    if len(query.descriptors) == 0 or len(train.descriptors) == 0:
        return []
    ms = matcher.match(query.descriptors, train.descriptors)
    return sorted((m.queryIdx, m.trainIdx) for m in ms if m.distance < 64)


def solve_pnp(query: Features, train: Features, pairs: list[tuple[int, int]], camera: PinholeCamera,
              reproj_error: float) -> tuple[np.ndarray | None, int]:
    """Pose of the query camera in the train camera's optical frame from 2D–3D matches.

    Returns:
        (4×4 transform or None, number of RANSAC inliers).
    """
    pairs = [(q, t) for q, t in pairs if np.isfinite(train.points[t, 2])]
    if len(pairs) < 6:
        return None, 0
    qi = np.array([p[0] for p in pairs])
    ti = np.array([p[1] for p in pairs])
    obj = train.points[ti].astype(np.float64)
    img = query.pixels[qi].astype(np.float64)
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(obj, img, camera.K, None, iterationsCount=200,
                                                 reprojectionError=reproj_error, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok or inliers is None:
        return None, 0
    R, _ = cv2.Rodrigues(rvec)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = tvec.ravel()
    # solvePnP maps train-frame points into the query camera; we want the query camera in the train frame
    return np.linalg.inv(T), int(len(inliers))
