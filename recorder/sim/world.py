"""The pybullet world: a scene, a cylinder robot with discrete actions, an RGB-D camera.

The robot's pose is kept exactly (Python floats) and moved kinematically; pybullet
checks each sub-step for contacts, so a blocked forward stops at the wall instead of
passing through it.  Rendering uses ER_TINY_RENDERER, which gives identical pixels
in every process.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile

import cv2
import numpy as np
from recorder.sim._pybullet import pb

from recorder.agent.actions import Action
from recorder.sim.scene import Box, SceneSpec
from recorder.sim.textures import make_texture
from recorder.config import RobotConfig, SimConfig
from replay.camera import PinholeCamera
from replay.recorded import CameraConfig

_CAM, _ROBOT, _SIM = CameraConfig(), RobotConfig(), SimConfig()

# vertices per visual mesh (pybullet caps the size of one createVisualShape call)
_MAX_VERTS = 4000


# TinyRenderer does not clip triangles at the near plane: a large face with a corner
# behind the camera is dropped whole.  Faces are therefore cut into small quads.
_MAX_QUAD = 0.35


def _box_faces(b: Box, scale: float, skip_bottom: bool = True):
    """Vertices, indices, uvs and normals of a box's faces, tessellated, UVs in metres / scale."""
    x0, y0, x1, y1 = b.bounds
    z0, z1 = b.z0, b.z0 + b.sz
    verts: list[list[float]] = []
    idx: list[int] = []
    uvs: list[list[float]] = []
    normals: list[list[int]] = []

    def face(origin, du, dv, n):
        o, du, dv = np.asarray(origin, float), np.asarray(du, float), np.asarray(dv, float)
        lu, lv = float(np.linalg.norm(du)), float(np.linalg.norm(dv))
        nu, nv = max(1, int(np.ceil(lu / _MAX_QUAD))), max(1, int(np.ceil(lv / _MAX_QUAD)))
        base = len(verts)
        for j in range(nv + 1):
            for i in range(nu + 1):
                p = o + du * (i / nu) + dv * (j / nv)
                verts.append([float(p[0]), float(p[1]), float(p[2])])
                uvs.append([lu * i / nu / scale, lv * j / nv / scale])
                normals.append(n)
        for j in range(nv):
            for i in range(nu):
                a = base + j * (nu + 1) + i
                idx.extend([a, a + 1, a + nu + 2, a, a + nu + 2, a + nu + 1])

    face([x0, y0, z0], [x1 - x0, 0, 0], [0, 0, z1 - z0], [0, -1, 0])
    face([x1, y1, z0], [x0 - x1, 0, 0], [0, 0, z1 - z0], [0, 1, 0])
    face([x0, y1, z0], [0, y0 - y1, 0], [0, 0, z1 - z0], [-1, 0, 0])
    face([x1, y0, z0], [0, y1 - y0, 0], [0, 0, z1 - z0], [1, 0, 0])
    face([x0, y0, z1], [x1 - x0, 0, 0], [0, y1 - y0, 0], [0, 0, 1])
    if not skip_bottom:
        face([x0, y1, z0], [x1 - x0, 0, 0], [0, y0 - y1, 0], [0, 0, -1])
    return verts, idx, uvs, normals


class World:
    """A scene in a pybullet DIRECT instance, with the robot and its camera.

    Args:
        spec: the scene.
        camera: image size and intrinsics of the robot's camera.
        mount_height: camera height above the floor (m).
        near, far: clip planes (m); depth outside them is missing (0).
        radius, body_height: the robot's cylinder.
        forward_speed (m/s), turn_speed (rad/s), control_rate (Hz): action semantics.
        substeps: contact checks per forward action.
        depth_noise_std: relative Gaussian depth noise, drawn from ``seed``.
        seed: seeds the depth noise.
    """

    # the defaults are the configuration's (camera, robot and sim sections), never copies
    def __init__(self, spec: SceneSpec, camera: PinholeCamera, *, mount_height: float = _CAM.mount_height,
                 near: float = _CAM.near, far: float = _CAM.far, radius: float = _ROBOT.radius,
                 body_height: float = _ROBOT.body_height, forward_speed: float = _ROBOT.forward_speed,
                 turn_speed: float = math.radians(_ROBOT.turn_speed_deg), control_rate: float = _SIM.control_rate,
                 substeps: int = _SIM.physics_substeps, depth_noise_std: float = _CAM.depth_noise_std,
                 seed: int = 0):
        self.spec = spec
        # TinyRenderer puts the optical axis on column W/2, half a pixel right of the
        # nominal (W-1)/2 (measured: inter-frame depth reprojection residuals drop 7×
        # with it).  The camera reported, logged and given to SLAM is the true one.
        self.camera = dataclasses.replace(camera, cx=camera.cx + 0.5)
        self.mount_height = mount_height
        self.near, self.far = near, far
        self.radius, self.body_height = radius, body_height
        self.dt = 1.0 / control_rate
        self.forward_step = forward_speed * self.dt
        self.turn_step = turn_speed * self.dt
        self.substeps = substeps
        self.depth_noise_std = depth_noise_std
        self._rng = np.random.default_rng(seed)
        self._client = pb.connect(pb.DIRECT)
        self._build()
        self.x, self.y, self.yaw = spec.start
        self.bumps = 0
        self._proj = pb.computeProjectionMatrixFOV(camera.vfov_deg, camera.width / camera.height, near, far,
                                                   physicsClientId=self._client)

    # -- construction ---------------------------------------------------------------------------
    def _build(self) -> None:
        c = self._client
        by_mat: dict[str, list[Box]] = {}
        for b in self.spec.boxes:
            by_mat.setdefault(b.material, []).append(b)
        with tempfile.TemporaryDirectory(prefix="vslam-tex-") as tmp:
            for name in sorted(by_mat):
                m = self.spec.materials[name]
                path = os.path.join(tmp, f"{name}.png")
                cv2.imwrite(path, make_texture(m)[:, :, ::-1])
                tex = pb.loadTexture(path, physicsClientId=c)
                meshes: list[tuple[list, list, list, list]] = [([], [], [], [])]
                for b in by_mat[name]:
                    bv, bi, bu, bn = _box_faces(b, m.scale_m, skip_bottom=b.kind != "ceiling")
                    if len(meshes[-1][0]) + len(bv) > _MAX_VERTS and meshes[-1][0]:
                        meshes.append(([], [], [], []))
                    v, ix, uv, n = meshes[-1]
                    ix.extend(j + len(v) for j in bi)
                    v.extend(bv)
                    uv.extend(bu)
                    n.extend(bn)
                for v, ix, uv, n in meshes:
                    vs = pb.createVisualShape(pb.GEOM_MESH, vertices=v, indices=ix, uvs=uv, normals=n,
                                              physicsClientId=c)
                    body = pb.createMultiBody(0, -1, vs, physicsClientId=c)
                    pb.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1],
                                         physicsClientId=c)
        # a body without a visual shape is rendered from its collision shape: give collision
        # bodies a speck of a visual far below the floor instead
        hidden = pb.createVisualShape(pb.GEOM_SPHERE, radius=1e-3, visualFramePosition=[0, 0, -50],
                                      rgbaColor=[0, 0, 0, 0], physicsClientId=c)
        self._obstacles = set()
        for b in self.spec.obstacles(max_height=self.body_height):
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[b.sx / 2, b.sy / 2, b.sz / 2],
                                          physicsClientId=c)
            body = pb.createMultiBody(0, col, hidden, [b.cx, b.cy, b.z0 + b.sz / 2], physicsClientId=c)
            self._obstacles.add(body)
        col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=self.radius, height=self.body_height - 0.04,
                                      physicsClientId=c)
        # mass > 0 so the broadphase pairs it with the static scene
        self._robot = pb.createMultiBody(1.0, col, hidden, [0, 0, self.body_height / 2 + 0.02],
                                         physicsClientId=c)

    def close(self) -> None:
        """Disconnect the pybullet instance."""
        if self._client is not None:
            pb.disconnect(self._client)
            self._client = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- state ----------------------------------------------------------------------------------
    @property
    def pose(self) -> tuple[float, float, float]:
        """The true pose (x, y, yaw) in the scene frame; for the log's ground truth only."""
        return (self.x, self.y, self.yaw)

    def collides(self, x: float, y: float) -> bool:
        """Whether the robot's cylinder at (x, y) penetrates an obstacle."""
        c = self._client
        pb.resetBasePositionAndOrientation(self._robot, [x, y, self.body_height / 2 + 0.02], [0, 0, 0, 1],
                                           physicsClientId=c)
        # contacts go stale after a reset unless collision detection runs again
        pb.performCollisionDetection(physicsClientId=c)
        for cp in pb.getContactPoints(bodyA=self._robot, physicsClientId=c):
            if cp[2] in self._obstacles and cp[8] < -1e-4:
                return True
        return False

    def set_pose(self, x: float, y: float, yaw: float) -> bool:
        """Teleport the robot (scripted trajectories); refuses a pose inside an obstacle.

        Returns:
            True if the pose was taken.
        """
        if self.collides(x, y):
            return False
        self.x, self.y, self.yaw = float(x), float(y), float(yaw)
        return True

    def step(self, action: Action | int) -> bool:
        """Execute one discrete action for one control period.

        Returns:
            False if a forward motion was blocked (the robot stops at the obstacle).
        """
        a = Action(int(action))
        if a == Action.LEFT:
            self.yaw = math.atan2(math.sin(self.yaw + self.turn_step), math.cos(self.yaw + self.turn_step))
        elif a == Action.RIGHT:
            self.yaw = math.atan2(math.sin(self.yaw - self.turn_step), math.cos(self.yaw - self.turn_step))
        elif a == Action.FORWARD:
            d = self.forward_step / self.substeps
            cx, cy = math.cos(self.yaw), math.sin(self.yaw)
            for _ in range(self.substeps):
                nx, ny = self.x + d * cx, self.y + d * cy
                if self.collides(nx, ny):
                    self.bumps += 1
                    return False
                self.x, self.y = nx, ny
        return True

    # -- sensing --------------------------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """RGB (uint8 H×W×3) and metric z-depth (float32 H×W, 0 = missing) from the camera."""
        c = self._client
        cam = self.camera
        eye = [self.x, self.y, self.mount_height]
        target = [self.x + math.cos(self.yaw), self.y + math.sin(self.yaw), self.mount_height]
        view = pb.computeViewMatrix(eye, target, [0, 0, 1], physicsClientId=c)
        _, _, rgba, zbuf, _ = pb.getCameraImage(
            cam.width, cam.height, view, self._proj, renderer=pb.ER_TINY_RENDERER,
            lightDirection=[0.4, 0.3, 1.0], lightColor=[1, 1, 1], lightAmbientCoeff=0.55,
            lightDiffuseCoeff=0.45, lightSpecularCoeff=0.0, shadow=0, flags=pb.ER_NO_SEGMENTATION_MASK,
            physicsClientId=c)
        rgb = np.ascontiguousarray(np.reshape(rgba, (cam.height, cam.width, 4))[:, :, :3], dtype=np.uint8)
        z = np.reshape(np.asarray(zbuf, dtype=np.float64), (cam.height, cam.width))
        depth = self.far * self.near / (self.far - (self.far - self.near) * z)
        depth[z >= 1.0 - 1e-7] = 0.0
        depth = depth.astype(np.float32)
        if self.depth_noise_std > 0:
            noise = self._rng.standard_normal(depth.shape).astype(np.float32)
            depth = np.where(depth > 0, depth * (1.0 + self.depth_noise_std * noise), 0.0).astype(np.float32)
        return rgb, depth


def world_from_config(spec: SceneSpec, cfg, seed: int = 0) -> World:
    """Build a :class:`World` from a :class:`recorder.config.Config`."""
    cam = PinholeCamera.from_hfov(cfg.camera.width, cfg.camera.height, cfg.camera.hfov_deg)
    return World(spec, cam, mount_height=cfg.camera.mount_height, near=cfg.camera.near, far=cfg.camera.far,
                 radius=cfg.robot.radius, body_height=cfg.robot.body_height,
                 forward_speed=cfg.robot.forward_speed, turn_speed=math.radians(cfg.robot.turn_speed_deg),
                 control_rate=cfg.sim.control_rate, substeps=cfg.sim.physics_substeps,
                 depth_noise_std=cfg.camera.depth_noise_std, seed=seed)
