"""Point-to-plane registration in the floor plane (x, y, yaw), with a prior toward the guess.

Open3D's point-to-plane odometry solves for all six degrees of freedom; facing one plain wall
(one plane in depth, no texture) that system is singular and the frame is lost, although one
vertical plane still fixes the robot's heading and its distance to the wall (bench31/01, 4.1 s,
and /06, 4.4 s, in the look-around: every method from every start unsolved).  Here the motion is
the robot's own, three parameters in its base frame, and a weak prior toward the starting guess
holds what the view leaves free (the slide along the wall) where it was, so the system is never
singular and the measured directions are measured as before.  Gauss-Newton over the same
pyramids as the other methods (replay.slam.pyramids), coarse to fine, with projective data
association, Huber weights and the depth-outlier gate; no clock, no random draw.
"""

from __future__ import annotations

import math

import numpy as np

from replay.geometry import matrix_to_se2, se2_to_matrix
from replay.slam.pyramids import FramePyramid


def _huber(r: np.ndarray, delta: float) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= delta, 1.0, delta / np.maximum(a, 1e-12))


def align_planar_icp(source: FramePyramid, target: FramePyramid, guess: np.ndarray, T_bc: np.ndarray,
                     iterations: list[int], depth_outlier: float, depth_huber: float,
                     prior: float) -> tuple[np.ndarray, float, float, bool]:
    """The source frame's base pose in the target frame's base, in the floor plane.

    Args:
        source, target: the frames' pyramids (``levels[0]`` the finest).
        guess: 4×4 start (source base in target base).
        T_bc: the camera's pose in the base frame.
        iterations: Gauss-Newton steps per level, coarsest first.
        depth_outlier: correspondences farther apart than this (m) are left out.
        depth_huber: Huber threshold of the point-to-plane residual (m).
        prior: weight of the prior toward ``guess``, per correspondence (1/m², and per rad² at a
            lever of 1 m).

    Returns:
        (4×4 planar transform, fitness, inlier RMSE, solved); fitness is the share of the
        source's valid pixels with a correspondence, as Open3D's.
    """
    R_bc = T_bc[:3, :3]
    T_cb = np.linalg.inv(T_bc)
    x0 = np.array(matrix_to_se2(guess), float)
    x = x0.copy()
    n_levels = len(iterations)
    fitness, rmse, solved = 0.0, 0.0, False
    for k, iters in enumerate(iterations):
        s, t = source.levels[n_levels - 1 - k], target.levels[n_levels - 1 - k]
        K = t.K.numpy()
        P = s.get("vertex").numpy().reshape(-1, 3)
        P = P[np.isfinite(P).all(axis=1)].astype(np.float64)
        Q = t.get("vertex").numpy().astype(np.float64)
        Nm = t.get("normal").numpy().astype(np.float64)
        h, w = Q.shape[:2]
        if len(P) < 10:
            return guess.copy(), 0.0, 0.0, False
        for _ in range(int(iters)):
            T_cam = T_cb @ se2_to_matrix(*x) @ T_bc
            p = P @ T_cam[:3, :3].T + T_cam[:3, 3]
            z = p[:, 2]
            front = z > 1e-6
            u = np.full(len(p), -1, np.int64)
            v = np.full(len(p), -1, np.int64)
            u[front] = np.round(K[0, 0] * p[front, 0] / z[front] + K[0, 2]).astype(np.int64)
            v[front] = np.round(K[1, 1] * p[front, 1] / z[front] + K[1, 2]).astype(np.int64)
            inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            idx = np.flatnonzero(inside)
            q = Q[v[idx], u[idx]]
            n = Nm[v[idx], u[idx]]
            ok = np.isfinite(q).all(axis=1) & np.isfinite(n).all(axis=1)
            idx, q, n = idx[ok], q[ok], n[ok]
            pi = p[idx]
            near = np.linalg.norm(pi - q, axis=1) < depth_outlier
            idx, q, n, pi = idx[near], q[near], n[near], pi[near]
            m = len(idx)
            if m < 10:
                return guess.copy(), 0.0, 0.0, False
            r = np.einsum("ij,ij->i", n, pi - q)
            g = pi @ T_bc[:3, :3].T + T_bc[:3, 3]          # the points in the target's base frame
            nb = n @ R_bc.T                                 # their normals there
            J = np.stack([nb[:, 0], nb[:, 1], -nb[:, 0] * g[:, 1] + nb[:, 1] * g[:, 0]], axis=1)
            wgt = _huber(r, depth_huber)
            H = (J * wgt[:, None]).T @ J + prior * m * np.eye(3)
            b = (J * wgt[:, None]).T @ r + prior * m * (x - x0)
            delta = -np.linalg.solve(H, b)
            # left increment in the target's base frame: T <- E(delta) T
            E = se2_to_matrix(*delta)
            x = np.array(matrix_to_se2(E @ se2_to_matrix(*x)), float)
            fitness = m / len(P)
            rmse = float(math.sqrt(float(np.mean(r * r))))
            solved = True
            if abs(delta[0]) < 1e-6 and abs(delta[1]) < 1e-6 and abs(delta[2]) < 1e-7:
                break
    return se2_to_matrix(*x), float(fitness), rmse, solved
