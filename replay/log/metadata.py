"""Session metadata of a log: the Metadata records and attachments every log carries.

Records (MCAP Metadata, string → string):
    ``scene``     spec: the scene spec as JSON
    ``seeds``     one key per seed, decimal text
    ``config``    toml: the complete resolved configuration
    ``versions``  package → version, and ``vslam-explore.revision``: the git commit
                  (``-dirty`` with changed tracked files) when run from a checkout
    ``rosbag2``   serialized_metadata: what rosbag2's mcap storage writes at close
Attachments: ``scene.json``, ``config.toml``, ``ground_truth_map.png``.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import zlib
from functools import lru_cache
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from replay.grid import OccupancyGrid
from replay.log import types as T

SCENE, SEEDS, CONFIG, VERSIONS, ROSBAG2 = "scene", "seeds", "config", "versions", "rosbag2"

_PACKAGES = ("vslam-explore", "numpy", "scipy", "opencv-python-headless", "open3d", "torch",
             "pybullet", "mcap", "rosbags")


REVISION = "vslam-explore.revision"


@lru_cache(maxsize=1)
def code_revision() -> str | None:
    """The git commit this code runs from, ``<sha>`` or ``<sha>-dirty`` (tracked files
    changed); None outside a checkout (an installed wheel: its version says what it is)."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=20)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("-dirty" if dirty.returncode != 0 or dirty.stdout.strip() else "")


def package_versions(packages: tuple[str, ...] = _PACKAGES) -> dict[str, str]:
    """Versions of the packages a result depends on (absent ones left out), and the exact
    code: ``vslam-explore.revision`` when run from a git checkout."""
    out = {"python": ".".join(map(str, sys.version_info[:3]))}
    for name in packages:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            pass
    rev = code_revision()
    if rev:
        out[REVISION] = rev
    return out


def write_session(log: Any, *, scene_spec: Mapping[str, Any], seeds: Mapping[str, int],
                  config_toml: str, ground_truth: OccupancyGrid | None = None,
                  versions: Mapping[str, str] | None = None) -> None:
    """Write the session's metadata records and attachments to a LogWriter.

    Args:
        log: an open :class:`~replay.log.writer.LogWriter`.
        scene_spec: the scene generator's spec (JSON-serialisable).
        seeds: named seeds, e.g. {"scene": 3, "session": 0}.
        config_toml: the complete resolved configuration (``replay.config.to_toml``).
        ground_truth: the true map, attached as a PNG for people to look at.
        versions: package versions; default :func:`package_versions`.
    """
    scene_json = json.dumps(scene_spec, sort_keys=True, indent=1)
    log.add_metadata(SCENE, {"spec": scene_json})
    log.add_metadata(SEEDS, {k: str(int(v)) for k, v in seeds.items()})
    log.add_metadata(CONFIG, {"toml": config_toml})
    log.add_metadata(VERSIONS, dict(versions if versions is not None else package_versions()))
    log.add_attachment("scene.json", "application/json", scene_json.encode())
    log.add_attachment("config.toml", "application/toml", config_toml.encode())
    if ground_truth is not None:
        log.add_attachment("ground_truth_map.png", "image/png", grid_png(ground_truth))


def grid_png(grid: OccupancyGrid) -> bytes:
    """An 8-bit grey PNG of a grid as map_server saves it: free white, occupied black,
    unknown grey, +y up. Deterministic bytes (no timestamps)."""
    img: np.ndarray = np.full(grid.data.shape, 205, np.uint8)
    img[grid.data == 0] = 254
    img[grid.data >= 50] = 0
    img = img[::-1]
    h, w = img.shape
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def rosbag2_metadata(topics: list[tuple[str, str, int]], start_ns: int, end_ns: int) -> str:
    """The YAML of rosbag2's BagMetadata, as its mcap storage stores it in the file.

    Args:
        topics: (topic, msgtype, message count) per channel.
        start_ns, end_ns: first and last message log times.
    """
    count = sum(n for _, _, n in topics)
    duration = max(0, end_ns - start_ns)
    lines = ["version: 5", "storage_identifier: mcap",
             f"duration:\n  nanoseconds: {duration}",
             f"starting_time:\n  nanoseconds_since_epoch: {start_ns}",
             f"message_count: {count}", "topics_with_message_count:"]
    for topic, msgtype, n in topics:
        spec = T.TOPICS.get(topic)
        qos = T.qos_profiles(bool(spec and spec.latched))
        lines += ["  - topic_metadata:", f"      name: {json.dumps(topic)}",
                  f"      type: {json.dumps(msgtype)}", "      serialization_format: cdr",
                  f"      offered_qos_profiles: {json.dumps(qos)}",
                  f"    message_count: {n}"]
    if not topics:
        lines[-1] = "topics_with_message_count: []"
    lines += ['compression_format: ""', 'compression_mode: ""', "relative_file_paths: []",
              "files: []", "custom_data: {}", "ros_distro: humble"]
    return "\n".join(lines) + "\n"
