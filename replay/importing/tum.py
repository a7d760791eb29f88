"""TUM RGB-D dataset folders: ``rgb.txt``, ``depth.txt``, optional ``groundtruth.txt``.

Depth PNGs are 16-bit, scaled by 5000 (0.2 mm per step), and become float32 metres.
``groundtruth.txt`` holds ``timestamp tx ty tz qx qy qz qw``: the camera's optical
centre in the motion-capture frame.  Intrinsics come from ``--camera fx,fy,cx,cy``, a
named preset for the Freiburg cameras (the dataset's published values), or a
``camera.yaml`` in the folder (ORB-SLAM3 settings, as ``vslam-replay export --to tum``
writes; its ``vslam.T_base_camera`` turns the camera poses back into base poses).
"""

from __future__ import annotations

import heapq
from pathlib import Path
from typing import Iterator

import numpy as np

from replay.camera import PinholeCamera
from replay.geometry import matrix_from_quaternion
from replay.importing.core import Event, ImportError_, Source

# fx, fy, cx, cy of the TUM RGB-D cameras (vision.in.tum.de/data/datasets/rgbd-dataset/file_formats)
PRESETS = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
    "ros-default": (525.0, 525.0, 319.5, 239.5),
}
ALIASES = {"fr1": "freiburg1", "fr2": "freiburg2", "fr3": "freiburg3"}
DEPTH_SCALE = 5000.0


def parse_stamp(text: str) -> int:
    """Seconds as written (``1305031102.175304``) → integer nanoseconds, exactly."""
    neg = text.startswith("-")
    whole, _, frac = text.lstrip("+-").partition(".")
    if not whole.isdigit() or (frac and not frac.isdigit()) or len(frac) > 9:
        raise ValueError(text)
    ns = int(whole) * 1_000_000_000 + int((frac + "000000000")[:9])
    return -ns if neg else ns


def camera_of(spec: str) -> tuple[float, float, float, float]:
    """``fx,fy,cx,cy`` or a preset name (freiburg1/2/3, fr1/2/3, ros-default)."""
    name = ALIASES.get(spec.lower(), spec.lower())
    if name in PRESETS:
        return PRESETS[name]
    try:
        vals = tuple(float(x) for x in spec.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 4:
        raise ImportError_(f"--camera {spec!r}: give fx,fy,cx,cy or one of {', '.join(PRESETS)}, fr1, fr2, fr3")
    return vals


def _rows(path: Path) -> Iterator[tuple[int, str, list[str]]]:
    """(line number, line, fields) of a TUM text file's lines that are not blank or comments."""
    for i, line in enumerate(path.read_text().splitlines(), 1):
        s = line.strip()
        if s and not s.startswith("#"):
            yield i, s, s.split()


def _list(folder: Path, name: str) -> list[tuple[int, Path]]:
    f = folder / name
    if not f.is_file():
        raise ImportError_(f"{folder}: TUM folder has no {name}")
    out = []
    for i, s, parts in _rows(f):
        try:
            t = parse_stamp(parts[0])
        except (ValueError, IndexError):
            raise ImportError_(f"{f} line {i}: expected 'timestamp filename', got {s[:80]!r}") from None
        if len(parts) < 2:
            raise ImportError_(f"{f} line {i}: expected 'timestamp filename', got {s[:80]!r}")
        p = folder / parts[1]
        if not p.is_file():
            raise ImportError_(f"{f} line {i}: {parts[1]} does not exist")
        out.append((t, p))
    return sorted(out, key=lambda x: x[0])


def read_trajectory(path: Path) -> list[tuple[int, np.ndarray]]:
    """A TUM trajectory file as (ns, 4×4) poses; a malformed line is an error naming it."""
    out = []
    for i, s, parts in _rows(path):
        try:
            if len(parts) != 8:
                raise ValueError
            t = parse_stamp(parts[0])
            tx, ty, tz, qx, qy, qz, qw = (float(x) for x in parts[1:])
            if not all(np.isfinite([tx, ty, tz, qx, qy, qz, qw])) or qx * qx + qy * qy + qz * qz + qw * qw < 1e-12:
                raise ValueError
        except ValueError:
            raise ImportError_(f"{path} line {i}: expected 'timestamp tx ty tz qx qy qz qw', "
                               f"got {s[:80]!r}") from None
        M = np.eye(4)
        M[:3, :3] = matrix_from_quaternion(qx, qy, qz, qw)
        M[:3, 3] = (tx, ty, tz)
        out.append((t, M))
    return sorted(out, key=lambda x: x[0])


def _yaml(folder: Path) -> dict:
    """The keys of a camera.yaml (OpenCV FileStorage) that import uses, or {}."""
    f = folder / "camera.yaml"
    if not f.is_file():
        return {}
    import cv2
    fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise ImportError_(f"{f}: not an OpenCV YAML file")
    out: dict = {}
    try:
        for key in ("Camera1.fx", "Camera1.fy", "Camera1.cx", "Camera1.cy", "Camera.fx", "Camera.fy", "Camera.cx",
                    "Camera.cy", "RGBD.DepthMapFactor", "DepthMapFactor", "vslam.mount_height"):
            node = fs.getNode(key)
            if not node.empty() and node.isReal() or (not node.empty() and node.isInt()):
                out[key] = float(node.real())
        node = fs.getNode("vslam.T_base_camera")
        if not node.empty():
            m = (np.array([node.at(i).real() for i in range(node.size())], dtype=float) if node.isSeq()
                 else node.mat())
            if m is not None and np.asarray(m).size == 16:
                out["T_base_camera"] = np.asarray(m, dtype=float).reshape(4, 4)
    finally:
        fs.release()
    return out


def open_tum(folder: str | Path, *, camera: str | None = None) -> Source:
    """Open a TUM RGB-D folder (see the module)."""
    import cv2

    folder = Path(folder)
    if not folder.is_dir():
        raise ImportError_(f"{folder}: no such TUM folder")
    rgbs = _list(folder, "rgb.txt")
    depths = _list(folder, "depth.txt")
    if not rgbs or not depths:
        raise ImportError_(f"{folder}: {'rgb.txt' if not rgbs else 'depth.txt'} lists no image")
    gt_file = folder / "groundtruth.txt"
    gts = read_trajectory(gt_file) if gt_file.is_file() else []
    yml = _yaml(folder)
    picked: list[str] = []
    if camera is not None:
        fx, fy, cx, cy = camera_of(camera)
    elif "Camera1.fx" in yml or "Camera.fx" in yml:
        pre = "Camera1." if "Camera1.fx" in yml else "Camera."
        fx, fy, cx, cy = (yml[pre + k] for k in ("fx", "fy", "cx", "cy"))
        picked.append("intrinsics: camera.yaml")
    else:
        raise ImportError_(f"{folder}: no camera.yaml: give the intrinsics with --camera fx,fy,cx,cy or a preset "
                           f"({', '.join(PRESETS)})")
    scale = yml.get("RGBD.DepthMapFactor", yml.get("DepthMapFactor", DEPTH_SCALE))
    first = cv2.imread(str(rgbs[0][1]), cv2.IMREAD_UNCHANGED)
    if first is None:
        raise ImportError_(f"{rgbs[0][1]}: not an image")
    cam = PinholeCamera(first.shape[1], first.shape[0], fx, fy, cx, cy)
    T_bc = yml.get("T_base_camera")
    inv_bc = None if T_bc is None else np.linalg.inv(T_bc)

    def rgb_of(p: Path):
        def load():
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if img is None or img.dtype != np.uint8:
                raise ImportError_(f"{p}: not an 8-bit colour image")
            from replay.importing.images import to_rgb
            if img.ndim == 2:
                return to_rgb(img, "mono8")
            return to_rgb(img, "bgra8" if img.shape[2] == 4 else "bgr8")
        return load

    def depth_of(p: Path):
        def load():
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if img is None or img.dtype != np.uint16 or img.ndim != 2:
                raise ImportError_(f"{p}: not a 16-bit depth PNG")
            return (img.astype(np.float32) / np.float32(scale)).astype(np.float32)
        return load

    def events() -> Iterator[Event]:
        streams = [((t, 0, i), Event("rgb", t, rgb_of(p))) for i, (t, p) in enumerate(rgbs)], \
                  [((t, 1, i), Event("depth", t, depth_of(p))) for i, (t, p) in enumerate(depths)], \
                  [((t, 2, i), Event("gt", t, M if inv_bc is None else M @ inv_bc)) for i, (t, M) in enumerate(gts)]
        for _, ev in heapq.merge(*streams, key=lambda x: x[0]):
            yield ev

    statics = []
    if T_bc is not None:
        from replay.log.messages import Transform
        statics = [Transform("base_link", "camera_color_optical_frame", T_bc)]

    def events_with_static() -> Iterator[Event]:
        if statics:
            yield Event("static", 0, statics)
        yield from events()

    gt_desc = None
    if gts:
        gt_desc = ("groundtruth.txt (base pose: camera pose · T_base_camera⁻¹ from camera.yaml)" if inv_bc is not None
                   else "groundtruth.txt (camera pose)")
    notes = [] if scale == DEPTH_SCALE else [f"depth scale {scale:g} per metre (camera.yaml)"]
    return Source(format="tum", path=folder, camera=cam, events=events_with_static,
                  topics={"rgb": "rgb.txt", "depth": "depth.txt", **({"gt": "groundtruth.txt"} if gts else {})},
                  picked=picked, gt_desc=gt_desc, notes=notes, start_from_gt=inv_bc is not None)
