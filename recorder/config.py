"""The recorder's configuration tree: every knob of a session, in one typed object.

Sections: sim, camera, robot, slam, explore, planner, follower, recorder.  The
whole resolved tree is written into every log as TOML.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from recorder.agent.config import ExploreConfig, FollowerConfig, PlannerConfig
from replay.config import ConfigError, apply_overrides, from_toml, param, to_dict, to_toml
from replay.metrics.coverage import VARIANTS  # one definition, the paper's order
# the sections replay reads back from a log are defined there, once (replay.recorded)
from replay.recorded import NOT_EXPERIMENT, CameraConfig, RecorderConfig
from replay.slam.config import MONO_DEFAULTS, SlamConfig, mono_overrides


@dataclass
class SimConfig:
    """The pybullet world."""

    control_rate: float = param(10.0, "action and camera rate (Hz)", range=(1.0, 100.0))
    physics_substeps: int = param(4, "collision sub-steps per action", range=(1, 100))
    start_jitter: float = param(0.1, "seeded start-position jitter (m) between repeats",
                                range=(0.0, 1.0))
    start_yaw_jitter_deg: float = param(10.0, "seeded start-heading jitter (deg)", range=(0.0, 180.0))


@dataclass
class RobotConfig:
    """The cylinder robot and its discrete actions."""

    radius: float = param(0.2, "body radius (m)", range=(0.05, 1.0))
    body_height: float = param(1.3, "body height (m)", range=(0.1, 3.0))
    forward_speed: float = param(0.25, "forward speed (m/s)", range=(0.01, 5.0))
    turn_speed_deg: float = param(30.0, "turning speed (deg/s)", range=(1.0, 360.0))


@dataclass
class Config:
    """The whole configuration of a session."""

    sim: SimConfig = field(default_factory=SimConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    follower: FollowerConfig = field(default_factory=FollowerConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)


def variant_explore(variant: str) -> ExploreConfig:
    """The explore section of a variant preset; presets are cumulative (paper, Table 1).

    base:   explore_lite as released (gain_scale 1.0, min_frontier_size 0.75 m);
    bump:   + bump detector;
    expand: + max-pool to 0.1 m and obstacle growth;
    orient: + path-length cost and orientation term (gain 0.1; frontiers of 1.0 m first, then
            down to 0.75 m; docs/agent.md).

    Raises:
        ConfigError: unknown variant.
    """
    if variant not in VARIANTS:
        raise ConfigError(f"unknown variant {variant!r}: valid variants: {', '.join(VARIANTS)}")
    cfg = ExploreConfig()
    level = VARIANTS.index(variant)
    cfg.bump = level >= 1
    cfg.expand = level >= 2
    if level >= 3:
        cfg.use_path_cost = True
        cfg.orientation_scale = 10.0
        cfg.gain_scale = 0.1
        cfg.preferred_frontier_size = 1.0
    return cfg


def make_config(variant: str | None = None, overrides: list[str] | None = None,
                toml_path: str | Path | None = None) -> Config:
    """Resolve a configuration: variant preset, the monocular mode's SLAM defaults
    (``replay.slam.config.MONO_DEFAULTS``, when ``recorder.mode`` resolves to ``mono``), then a TOML
    file, then ``--set`` overrides.

    The variant follows one rule wherever it is chosen: ``variant`` (the command line's
    ``--variant``) wins, then ``--set recorder.variant``, then the file's ``recorder.variant``,
    then ``orient``.  Its preset fills the explore section, and explicit ``explore.*`` keys win
    over the preset.  In a file, an ``explore.*`` value equal to what the file's own variant's
    preset sets is the preset speaking, not a choice: so a log's whole ``config.toml`` run
    with ``--variant base`` runs base, keeping only the keys that log really changed.

    Args:
        variant: the explicit variant, or None where none was given on the command line.
        overrides: ``section.key=value`` strings.
        toml_path: optional TOML file of overrides.

    Returns:
        The resolved, validated configuration.

    Raises:
        ConfigError: anything invalid, naming the key; ``variant`` and ``--set
            recorder.variant`` disagreeing.
    """
    flat = _read_toml(toml_path) if toml_path is not None else []
    # RTAB-Map's names may come bare: Grid/CellSize=0.1 is slam.Grid/CellSize=0.1
    overrides = [f"slam.{o}" if "/" in o.partition("=")[0] and "." not in o.partition("=")[0] else o
                 for o in (overrides or [])]
    set_variant, overrides = _take_variant(overrides, "--set recorder.variant")
    file_variant, flat = _take_variant(flat, f"recorder.variant in {toml_path}")
    if variant is not None and set_variant is not None and set_variant != variant:
        raise ConfigError(f"--variant {variant} and --set recorder.variant={set_variant} disagree: give one")
    resolved = variant or set_variant or file_variant or "orient"
    variant_explore(resolved)  # an unknown variant, named
    flat = _without_preset(flat, file_variant or resolved)
    flat = _without_derived_radius(flat)
    cfg = _resolve(resolved, [], flat, overrides)
    if cfg.recorder.mode == "mono":
        # the mode is known only once everything is applied; then apply it all again on top of
        # the monocular defaults, so that the file and --set still win
        cfg = _resolve(resolved, mono_overrides("slam."), flat, overrides)
    if not any(item.partition("=")[0].strip() == "planner.robot_radius" for item in flat + overrides):
        # the planner inflates obstacles by the body's radius unless told otherwise
        cfg.planner.robot_radius = cfg.robot.radius
    return cfg


def _without_derived_radius(flat: list[str]) -> list[str]:
    """A file's items less a ``planner.robot_radius`` equal to its own ``robot.radius`` (a log's
    config.toml holds both): that value follows the body's radius, it is not a choice."""
    from replay.config import _parse_value
    vals = {item.partition("=")[0].strip(): _parse_value(item.partition("=")[2].strip()) for item in flat}
    body = vals.get("robot.radius", RobotConfig().radius)
    return [item for item in flat
            if not (item.partition("=")[0].strip() == "planner.robot_radius" and vals["planner.robot_radius"] == body)]


def _take_variant(items: list[str], where: str) -> tuple[str | None, list[str]]:
    """The last ``recorder.variant`` of ``key=value`` items, and the items without it."""
    from replay.config import _parse_value
    found = None
    rest = []
    for item in items:
        key, _, raw = item.partition("=")
        if key.strip() == "recorder.variant":
            value = _parse_value(raw.strip())
            if value not in VARIANTS:
                raise ConfigError(f"{where}: {value!r} is not one of {', '.join(VARIANTS)}")
            found = value
        else:
            rest.append(item)
    return found, rest


def _without_preset(flat: list[str], variant: str) -> list[str]:
    """A file's items less the ``explore.*`` values its variant's preset sets anyway."""
    from replay.config import _parse_value
    preset = to_dict(variant_explore(variant))
    keep = []
    for item in flat:
        key, _, raw = item.partition("=")
        section, _, name = key.strip().partition(".")
        if section == "explore" and name in preset and _parse_value(raw.strip()) == preset[name]:
            continue
        keep.append(item)
    return keep


def _resolve(variant: str, defaults: list[str], flat: list[str], overrides: list[str] | None) -> Config:
    cfg = Config(explore=variant_explore(variant))
    cfg.recorder.variant = variant
    for layer in (defaults, flat, overrides):
        if layer:
            cfg = apply_overrides(cfg, layer)
    return cfg


def _read_toml(toml_path: str | Path) -> list[str]:
    """A TOML file of overrides as ``section.key=value`` strings."""
    import tomllib

    p = Path(toml_path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"cannot read configuration {p}: {err.strerror}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{p}: not a TOML text file (byte {err.start} is not UTF-8 text; "
                          "a log's configuration is its config.toml attachment)") from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML: {err}") from err
    return list(_flatten(data))


def _flatten(d: dict, prefix: str = ""):
    import json
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}={json.dumps(v) if isinstance(v, str) else _scalar(v)}"


def _scalar(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_scalar(x) if not isinstance(x, str) else f'"{x}"' for x in v) + "]"
    return repr(v)


def preset_changes(cfg: Config) -> list[str]:
    """``key=value`` for each key in which ``cfg`` differs from its own variant's preset in its
    mode, localisation and session length: what was set by hand (``--set``, a file), so that a
    result can say it is not the preset it is named after.  Sorted by key; [] for the preset."""
    r = cfg.recorder
    ref = make_config(r.variant, [f"recorder.mode={r.mode}", f"recorder.localisation={r.localisation}",
                                  f"recorder.duration={r.duration!r}"])
    preset = set(_flatten(to_dict(ref)))
    return sorted(item for item in _flatten(to_dict(cfg))
                  if item not in preset and item.partition("=")[0] not in NOT_EXPERIMENT)


def config_to_toml(cfg: Config) -> str:
    """TOML text of the whole configuration (stored in every log)."""
    return to_toml(cfg)


def config_from_toml(text: str) -> Config:
    """Parse the TOML text written by :func:`config_to_toml`."""
    return from_toml(Config, text)


__all__ = ["Config", "ConfigError", "VARIANTS", "MONO_DEFAULTS", "make_config", "variant_explore",
           "config_to_toml", "config_from_toml", "preset_changes", "dataclasses"]
