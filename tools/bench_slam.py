"""Benchmark SLAM (replay/slam) on scripted closed loops in simulated apartments.

Scenes: three bench31 apartments.  Each scene: a 360° look-around at the start pose, then laps of the largest
axis-aligned rectangle that fits around the start with clearance, back to the start
(at least 60 s of driving at 0.25 m/s and 30°/s, 10 Hz).  The true pose is used only
for scoring.  Prints ATE RMSE, final drift as % of path with loop closure off and
on, tracking losses, map IoU against the ground truth (aligned by the known start
pose), and ms per frame of the odometry call alone (the step's own tracking
registration) and of the whole step, over every frame of the three loops at 160×120
and at 320×240, both from the same run.

Usage: python tools/bench_slam.py [--json] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

import numpy as np
from scipy import ndimage

from benchkit import Stopwatch, add_json_flag, finish
from odom_timer import OdomTimer
from recorder.sim import World, ground_truth_map
from recorder.sim.suites import load_scene
from replay.camera import PinholeCamera
from replay.config import apply_overrides
from replay.geometry import matrix_to_se2, se2_to_matrix, wrap_angle
from replay.grid import FREE, OCCUPIED, OccupancyGrid
from replay.slam import Slam, SlamConfig
from replay.slam.odometry import make_rgbd

# bench31 members of about 40, 90 and 140 m² (recorder/sim/suite_data/bench31.json)
SCENES = ["bench31/08", "bench31/22", "bench31/26"]
STEP_M = 0.025                 # forward per frame (0.25 m/s at 10 Hz)
STEP_YAW = math.radians(3.0)   # turn per frame (30°/s at 10 Hz)
DT_NS = 100_000_000
# The simulator renders with its principal point half a pixel right of the nominal
# (W - 1) / 2 of PinholeCamera.from_hfov (depth reprojection residuals drop 7x with
# it, at 160x120 and 320x240).  SLAM is given the camera the images really have,
# unless --nominal-camera.
SIM_CX_OFFSET = 0.5


def slam_camera(cam: PinholeCamera, nominal: bool = False) -> PinholeCamera:
    """The intrinsics SLAM gets for images rendered with ``cam``."""
    return cam if nominal else dataclasses.replace(cam, cx=cam.cx + SIM_CX_OFFSET)


def _turn(yaw: float, target: float) -> list[float]:
    out = []
    while abs(wrap_angle(target - yaw)) > 1e-9:
        d = wrap_angle(target - yaw)
        yaw = yaw + math.copysign(min(abs(d), STEP_YAW), d)
        out.append(yaw)
    return out


def loop_trajectory(spec, gt: OccupancyGrid, min_s: float = 60.0) -> list[tuple[float, float, float]]:
    """Poses (x, y, yaw), one per frame: look-around, then rectangle laps through free space."""
    free = gt.data == FREE
    clear = ndimage.distance_transform_edt(free) * gt.resolution

    def ok(x, y, clearance):
        r, c = gt.world_to_cell(x, y)
        return gt.inside(r, c) and clear[r, c] >= min(clearance, clear_start)

    r0, c0 = gt.world_to_cell(*spec.start[:2])
    clear_start = clear[r0, c0]

    x0, y0, yaw0 = spec.start
    # prefer loops whose corners leave room ahead: turning to face a wall 0.4 m away (often
    # a plain one) is a case for the loss tests, not for a drift figure
    for ahead in (1.2, 0.9, 0.6, 0.0):
        best = _best_rectangle(x0, y0, lambda x, y: ok(x, y, 0.4), lambda x, y: ok(x, y, 0.25), ahead)
        if best is not None and best[0] >= 4.0:
            break
    if best is None:
        raise RuntimeError(f"no loop fits around the start of {spec.id}")
    _, hd, sign, a, b = best
    poses = [(x0, y0, yaw0)]
    yaw = yaw0
    for _ in range(120):           # look-around, like the follower at the start
        yaw = wrap_angle(yaw + STEP_YAW)
        poses.append((x0, y0, yaw))
    x, y = x0, y0
    while True:
        for yy in _turn(yaw, hd):
            poses.append((x, y, yy))
        yaw = hd
        for side in (a, b, a, b):
            n = int(round(side / STEP_M))
            for _ in range(n):
                x, y = x + math.cos(yaw) * STEP_M, y + math.sin(yaw) * STEP_M
                poses.append((x, y, yaw))
            for yy in _turn(yaw, wrap_angle(yaw + sign * math.pi / 2)):
                poses.append((x, y, yy))
            yaw = wrap_angle(yaw + sign * math.pi / 2)
        if len(poses) >= min_s * 10:
            break
    return poses


def _best_rectangle(x0: float, y0: float, ok, ok_ahead, ahead: float) -> tuple | None:
    """Largest-perimeter rectangle (heading, turn sign, sides a, b) from the start with ``ok`` along it."""
    start = (x0, y0)
    best = None
    for h in range(4):
        for sign in (1, -1):
            for a in np.arange(0.5, 6.01, 0.25):
                for b in np.r_[0.0, np.arange(0.5, 6.01, 0.25)]:
                    hd = h * math.pi / 2
                    x0, y0 = start
                    x, y, yy = x0, y0, hd
                    for side in (a, b, a, b):
                        n = int(round(side / STEP_M))
                        good = all(ok(x + math.cos(yy) * STEP_M * i, y + math.sin(yy) * STEP_M * i)
                                   for i in range(0, n + 1, 4))
                        if not good:
                            break
                        x, y = x + math.cos(yy) * STEP_M * n, y + math.sin(yy) * STEP_M * n
                        if not (ok_ahead(x + math.cos(yy) * ahead, y + math.sin(yy) * ahead)
                                and ok_ahead(x + math.cos(yy + sign * math.pi / 2) * ahead,
                                             y + math.sin(yy + sign * math.pi / 2) * ahead)):
                            break
                        yy += sign * math.pi / 2
                    else:
                        per = 2 * (a + b)
                        if best is None or per > best[0]:
                            best = (per, hd, sign, a, b)
    return best


def render_sequence(spec, camera: PinholeCamera, poses) -> list[tuple[np.ndarray, np.ndarray]]:
    with World(spec, camera) as world:
        frames = []
        for p in poses:
            world.x, world.y, world.yaw = p  # scripted: the loop is checked collision-free above
            frames.append(world.render())
    return frames


def run_slam(cfg: SlamConfig, camera, frames):
    slam = Slam(cfg, camera)
    outs = [slam.step(rgb, d, k * DT_NS) for k, (rgb, d) in enumerate(frames)]
    return slam, outs


def score(spec, poses, outs) -> dict:
    T0 = np.linalg.inv(se2_to_matrix(*spec.start))
    truth = np.array([matrix_to_se2(T0 @ se2_to_matrix(*p))[:2] for p in poses])
    est = np.array([o.pose2d[:2] for o in outs])
    err = np.linalg.norm(truth - est, axis=1)
    path = float(np.sum(np.linalg.norm(np.diff(truth, axis=0), axis=1)))
    return {"ate": float(np.sqrt(np.mean(err ** 2))), "final": float(err[-1]), "path": path,
            "drift_pct": 100.0 * float(err[-1]) / path, "losses": outs[-1].n_losses,
            "loops": outs[-1].n_loop_closures, "keyframes": outs[-1].n_keyframes}


def map_iou(spec, gt: OccupancyGrid, grid: OccupancyGrid | None) -> float:
    """Mean IoU of free and occupied cells, over cells the estimate observed, in the scene frame."""
    if grid is None:
        return 0.0
    T = se2_to_matrix(*spec.start)
    rows, cols = np.nonzero(grid.data >= 0)
    xs = grid.origin[0] + (cols + 0.5) * grid.resolution
    ys = grid.origin[1] + (rows + 0.5) * grid.resolution
    wx = T[0, 0] * xs + T[0, 1] * ys + T[0, 3]
    wy = T[1, 0] * xs + T[1, 1] * ys + T[1, 3]
    gc = np.floor((wx - gt.origin[0]) / gt.resolution).astype(int)
    gr = np.floor((wy - gt.origin[1]) / gt.resolution).astype(int)
    inside = (gr >= 0) & (gr < gt.shape[0]) & (gc >= 0) & (gc < gt.shape[1])
    est = grid.data[rows, cols]
    g = np.full(est.shape, -1, np.int16)
    g[inside] = gt.data[gr[inside], gc[inside]]
    # occupied with one cell of tolerance: a wall seen 5 cm off is still that wall
    occ_near = ndimage.binary_dilation(gt.data == OCCUPIED, structure=np.ones((3, 3), bool))
    g_occ_near = np.zeros(est.shape, bool)
    g_occ_near[inside] = occ_near[gr[inside], gc[inside]]
    ious = []
    e_free, g_free = est == FREE, g == FREE
    ious.append(np.count_nonzero(e_free & g_free) / max(1, np.count_nonzero(e_free | g_free)))
    e_occ, g_occ = est == OCCUPIED, g == OCCUPIED
    ious.append(np.count_nonzero(e_occ & g_occ_near) / max(1, np.count_nonzero(e_occ | g_occ)))
    return float(np.mean(ious))


def timed_slam(cfg: SlamConfig, camera: PinholeCamera, frames) -> tuple[Slam, list, dict]:
    """Run SLAM on ``frames``, timing the odometry call alone and the whole step of each frame.

    The odometry call is the step's tracking registration (frame to keyframe, from the
    constant-velocity guess, with the keyframe's method), timed inside the very step it
    belongs to, so both figures come from one run on the same frames; the other
    registrations a step may make (fallback method, relocalisation, loop checks) count
    as step.  For reference, a pure frame-to-frame pass (each frame on the previous one
    from the identity, the default method) is timed interleaved on the same frames.
    """
    slam = Slam(cfg, camera)
    f2f = 0.0
    outs = []
    prev = None
    with OdomTimer() as timer:  # the first frame makes no registration: it only starts the map
        for k, (rgb, d) in enumerate(frames):
            stepped = timer.frames
            outs.append(slam.step(rgb, d, k * DT_NS))
            cur = make_rgbd(rgb, d)
            if prev is not None and timer.frames > stepped:
                with Stopwatch() as sw:
                    slam.odom.register(cur, prev, np.eye(4))
                f2f += sw.seconds
            prev = cur
    return slam, outs, {"odom": timer.odom_s, "step": timer.step_s, "registrations": timer.registrations_s,
                        "f2f": f2f, "frames": timer.frames}


def _ms(totals: list[dict]) -> dict:
    n = max(1, sum(t["frames"] for t in totals))
    out = {k: 1e3 * sum(t[k] for t in totals) / n for k in ("odom", "step", "registrations", "f2f")}
    out["frames"] = n
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_json_flag(ap)
    ap.add_argument("--quick", action="store_true", help="one scene, shorter timing (a smoke run)")
    ap.add_argument("--nominal-camera", action="store_true",
                    help="give SLAM the nominal intrinsics instead of the simulator's measured principal point")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="SLAM parameter override")
    args = ap.parse_args(argv)
    cfg = apply_overrides(SlamConfig(), args.set)
    cfg_noloop = apply_overrides(cfg, ["RGBD/LoopClosure=false"])
    cam = PinholeCamera.from_hfov(160, 120, 90.0)
    scam = slam_camera(cam, args.nominal_camera)
    rows = []
    scenes = SCENES[:1] if args.quick else SCENES
    t160, t320 = [], []
    cam320 = PinholeCamera.from_hfov(320, 240, 90.0)
    for scene_id in scenes:
        spec = load_scene(scene_id)
        gt = ground_truth_map(spec)
        poses = loop_trajectory(spec, gt)
        frames = render_sequence(spec, cam, poses)
        _, outs0 = run_slam(cfg_noloop, scam, frames)
        slam, outs1, t = timed_slam(cfg, scam, frames)
        t160.append(t)
        s0, s1 = score(spec, poses, outs0), score(spec, poses, outs1)
        iou = map_iou(spec, gt, slam.map())
        rows.append((spec.id, len(frames) / 10.0, s0, s1, iou))
        del frames
        frames = render_sequence(spec, cam320, poses[:300] if args.quick else poses)
        t320.append(timed_slam(cfg, slam_camera(cam320, args.nominal_camera), frames)[2])
        del frames
    print(f"{'scene':22s} {'dur s':>6s} {'path m':>7s} {'ATE m':>7s} {'drift% noloop':>13s} "
          f"{'drift% loop':>11s} {'losses':>6s} {'loops':>5s} {'kf':>4s} {'IoU':>5s}")
    for sid, dur, s0, s1, iou in rows:
        print(f"{sid:22s} {dur:6.1f} {s1['path']:7.2f} {s1['ate']:7.3f} {s0['drift_pct']:13.2f} "
              f"{s1['drift_pct']:11.2f} {s1['losses']:6d} {s1['loops']:5d} {s1['keyframes']:4d} {iou:5.2f}")
    t160, t320 = _ms(t160), _ms(t320)
    for size, t in (("160x120", t160), ("320x240", t320)):
        print(f"ms/frame {size} ({t['frames']} frames, all loops): odometry call {t['odom']:.2f}, whole step "
              f"{t['step']:.2f} ({t['step'] / t['odom']:.2f}x); all registrations of the step "
              f"{t['registrations']:.2f}, the rest {t['step'] - t['registrations']:.2f}; "
              f"pure frame-to-frame odometry {t['f2f']:.2f}")
    res = {
        "ate_rmse_m": round(float(np.mean([r[3]["ate"] for r in rows])), 4),
        "drift_pct_no_loop": round(float(np.mean([r[2]["drift_pct"] for r in rows])), 3),
        "drift_pct_loop": round(float(np.mean([r[3]["drift_pct"] for r in rows])), 3),
        "losses": int(sum(r[3]["losses"] for r in rows)),
        "map_iou": round(float(np.mean([r[4] for r in rows])), 3),
        "odom_ms_160": round(t160["odom"], 2), "step_ms_160": round(t160["step"], 2),
        "odom_ms_320": round(t320["odom"], 2), "step_ms_320": round(t320["step"], 2),
        "step_over_odom_160": round(t160["step"] / t160["odom"], 3),
        "step_over_odom_320": round(t320["step"] / t320["odom"], 3),
    }
    return finish(res, args.json)


if __name__ == "__main__":
    sys.exit(main())
