"""A log's recorded configuration, read back as the typed tree.

The recorder writes its whole resolved configuration into every log (the ``config``
metadata record, TOML).  Replay tools read the sections they use through
:class:`RecordedConfig`: ``cfg.camera.mount_height``, ``cfg.recorder.localisation``,
``cfg.slam``.  The sections live here, in ``replay``, because both sides need them and
``recorder`` imports ``replay``, never the reverse; ``recorder.config`` builds its whole
tree from them.  The recorder-only sections (sim, robot, explore, planner, follower) stay
in the recorder, and replay keeps them as they were recorded.

A log written by an older version reads: a key it does not have takes its default here,
and :meth:`RecordedConfig.recorded` says whether the log itself gave it.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from typing import Any

from replay.config import ConfigError, from_dict, param
from replay.metrics.coverage import VARIANTS  # one definition, the paper's order
from replay.slam.config import SlamConfig

LOCALISATIONS = ("slam", "oracle")
CONFIG_RECORD = "config"
# keys that change a log's bytes but not what ran; the variant, mode and localisation are in the label
NOT_EXPERIMENT = ("recorder.variant", "recorder.mode", "recorder.localisation", "recorder.compression",
                  "recorder.chunk_seconds")


@dataclass
class CameraConfig:
    """The robot's RGB-D camera."""

    width: int = param(160, "image width (px)", choices=None, range=(16, 1280))
    height: int = param(120, "image height (px)", range=(12, 960))
    hfov_deg: float = param(90.0, "horizontal field of view (deg)", range=(10.0, 170.0))
    mount_height: float = param(1.25, "camera height above the floor (m)", range=(0.05, 3.0))
    near: float = param(0.05, "near clip plane (m)", range=(0.001, 1.0))
    far: float = param(10.0, "far clip plane (m); depth beyond is missing", range=(1.0, 100.0))
    depth_noise_std: float = param(0.0, "seeded Gaussian depth noise, relative (σ/depth)",
                                   range=(0.0, 0.2))


@dataclass
class RecorderConfig:
    """The session loop and the log it writes."""

    variant: str = param("orient", "exploration variant (cumulative presets)", choices=VARIANTS)
    mode: str = param("rgbd", "depth source for SLAM", choices=("rgbd", "mono"))
    localisation: str = param("slam", "the agent's pose: slam (estimated from the images) or oracle (the "
                              "logged true pose, an ablation; the grid is still built from depth)",
                              choices=LOCALISATIONS)
    duration: float = param(240.0, "session length (simulated s)", range=(0.1, 36000.0))
    map_rate: float = param(1.0, "/slam/map output rate (Hz)", range=(0.01, 100.0))
    chunk_seconds: float = param(1.0, "close a log chunk at least this often (log time, s)",
                                 range=(0.01, 60.0))
    compression: str = param("zstd", "MCAP chunk compression", choices=("zstd", "lz4", "none"))
    depth_encoding: str = param("32FC1", "depth image encoding in the log", choices=("32FC1", "16UC1"))


# the sections replay reads, typed; the rest of a recorded tree is the recorder's own
_SECTIONS: dict[str, type] = {"camera": CameraConfig, "recorder": RecorderConfig, "slam": SlamConfig}


@dataclass
class RecordedConfig:
    """The configuration a log was recorded with, as replay reads it.

    Attributes:
        camera, recorder, slam: the typed sections; a key the log lacks has its default.
        tree: the whole recorded tree as nested dicts, every section as it was written
            ({} for a log that records none, e.g. one imported without SLAM).
    """

    camera: CameraConfig = field(default_factory=CameraConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    tree: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_tree(cls, tree: dict[str, Any]) -> RecordedConfig:
        """Type the sections replay reads out of a recorded tree.

        Raises:
            ConfigError: a key of those sections this version does not know, or a bad value.
        """
        # a section the log recorded: its missing keys are ones the code that wrote it did not have
        sections = {name: from_dict(sec, tree[name], prefix=f"{name}.", recorded=True) if name in tree
                    else from_dict(sec, {}, prefix=f"{name}.") for name, sec in _SECTIONS.items()}
        return cls(tree=tree, **sections)

    @classmethod
    def from_metadata(cls, meta: dict[str, dict[str, str]]) -> RecordedConfig | None:
        """The ``config`` record of a log's metadata, or None where it has none.

        Raises:
            ConfigError: the record is not TOML, or a typed section holds a bad key or value.
        """
        if CONFIG_RECORD not in meta:
            return None
        try:
            tree = tomllib.loads(meta[CONFIG_RECORD]["toml"])
        except (KeyError, tomllib.TOMLDecodeError) as err:
            raise ConfigError(f"the '{CONFIG_RECORD}' record is not a TOML configuration: {err}") from err
        return cls.from_tree(tree)

    def recorded(self, key: str) -> bool:
        """Whether the log itself gave a dotted key (``camera.mount_height``), not a default."""
        node: Any = self.tree
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
        return True


def flat_config(text: str | None) -> dict:
    """A recorded configuration TOML as ``{"section.key": value}`` ({} where there is none)."""
    if not text:
        return {}
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return {}
    flat: dict = {}

    def walk(d: dict, prefix: str) -> None:
        for k, v in d.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            else:
                flat[prefix + k] = v
    walk(tree, "")
    return flat
