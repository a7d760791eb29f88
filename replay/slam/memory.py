"""SLAM's memory: the keyframes, their pose graph, and what each looks like.

The keyframes are the nodes of the pose graph (replay/slam/graph.py).  Their appearance
is ORB features with depth (replay/slam/features.py), extracted once when first needed,
and the place index of their descriptors (replay/slam/places.py), which shortlists the
keyframes a view may show again.  Tracking, relocalisation and loop closure all look
keyframes up here, and verify a view against one the same way (:meth:`Memory.verify`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import matrix_to_se2, se2_to_matrix
from replay.slam import features as feat
from replay.slam.config import SlamConfig
from replay.slam.graph import Edge, PoseGraph
from replay.slam.mapping import Scan
from replay.slam.odometry import Odometry, Registration
from replay.slam.places import PlaceIndex

if TYPE_CHECKING:
    import open3d as o3d


@dataclass
class Keyframe:
    """One view kept in memory: a node of the pose graph."""

    id: int
    t_ns: int
    rgbd: o3d.t.geometry.RGBDImage
    rgb: np.ndarray
    depth: np.ndarray
    scan: Scan
    path_m: float                         # distance travelled when it was taken
    method: str                           # odometry method for frames tracked against it
    fallback: str
    free_dir: tuple[float, float] | None = None   # motion its view cannot constrain (degenerate)
    features: feat.Features | None = field(default=None, repr=False)
    segment: int = 0                      # tracking restarts (Odom/ResetCountdown) before it


class Memory:
    """The keyframes, the pose graph over them, and their appearance.

    Reads ``Vis/*`` (features), ``Kp/IndexShortlist`` (the place index) and
    ``RGBD/MinFitness`` with the odometry's failure limits (:meth:`verify`).
    """

    def __init__(self, config: SlamConfig, camera: PinholeCamera, odom: Odometry):
        self.cfg = config
        self.camera = camera
        self.odom = odom
        self.keyframes: list[Keyframe] = []
        self.graph = PoseGraph()
        self._orb = cv2.ORB.create(nfeatures=config.vis_max_features, edgeThreshold=15, patchSize=15,
                                   fastThreshold=7)
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
        self._places = PlaceIndex()          # the keyframes' ORB descriptors (Kp/IndexShortlist)

    def __len__(self) -> int:
        return len(self.keyframes)

    def __getitem__(self, kid: int) -> Keyframe:
        return self.keyframes[kid]

    def pose(self, kid: int) -> np.ndarray:
        """Keyframe ``kid``'s pose in the map (the graph's current estimate)."""
        return self.graph.poses[kid]

    def add(self, kf: Keyframe, pose: np.ndarray, edge: Edge | None) -> None:
        """Keep ``kf`` (its id is the next one) at ``pose``, tied to the graph by ``edge`` to it."""
        self.keyframes.append(kf)
        if self.cfg.index_shortlist > 0:
            self._places.add(kf.id, self.features(kf).descriptors)
        self.graph.add_node(pose)
        if edge is not None:
            edge.j = kf.id
            self.graph.add_edge(edge)

    # -- appearance --------------------------------------------------------------------------------
    def extract(self, rgb: np.ndarray, depth: np.ndarray) -> feat.Features:
        """ORB features of a view, with depth."""
        return feat.extract(self._orb, rgb, depth, self.camera)

    def features(self, kf: Keyframe) -> feat.Features:
        if kf.features is None:
            kf.features = self.extract(kf.rgb, kf.depth)
        return kf.features

    def ranked(self, query: feat.Features, allowed: list[int]) -> list[tuple[int, int]]:
        """(-matches, id) of the keyframes in ``allowed`` with at least Vis/MinInliers ORB
        matches to ``query``, most first: among the Kp/IndexShortlist keyframes the place index
        votes for (replay/slam/places.py), or among all of them when that is 0."""
        c = self.cfg
        if c.index_shortlist > 0:
            allowed = self._places.shortlist(query.descriptors, allowed, c.index_shortlist)
        ranked = []
        for kid in allowed:
            n = len(feat.match(self._matcher, query, self.features(self.keyframes[kid])))
            if n >= c.vis_min_inliers:
                ranked.append((-n, kid))
        ranked.sort()
        return ranked

    def pnp_guess(self, query: feat.Features, kf: Keyframe) -> tuple[np.ndarray | None, int]:
        """Planar pose of the query view in keyframe ``kf``'s base_link by ORB + PnP, with the
        number of matches or inliers (None below Vis/MinInliers)."""
        pairs = feat.match(self._matcher, query, self.features(kf))
        if len(pairs) < self.cfg.vis_min_inliers:
            return None, len(pairs)
        T_opt, n = feat.solve_pnp(query, self.features(kf), pairs, self.camera, self.cfg.vis_pnp_reprojection_error)
        if T_opt is None or n < self.cfg.vis_min_inliers:
            return None, n
        T = self.odom.T_bc @ T_opt @ self.odom.T_cb
        return se2_to_matrix(*matrix_to_se2(T)), n

    # -- geometry ----------------------------------------------------------------------------------
    def verify(self, cur, kf: Keyframe, guess: np.ndarray) -> Registration | None:
        """Dense registration of view ``cur`` against keyframe ``kf`` from ``guess``, good enough
        for a relocalisation or a loop (RGBD/MinFitness, Odom/MaxInlierRmse, Odom/MaxOutOfPlane),
        else None."""
        c = self.cfg
        reg = self.odom.register(cur, kf.rgbd, guess, kf.method)
        if not reg.solved or reg.fitness < c.reloc_min_fitness or reg.inlier_rmse > c.odom_max_rmse \
                or reg.out_of_plane > c.odom_max_out_of_plane:
            return None
        return reg
