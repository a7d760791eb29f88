"""The configuration tree: TOML round trip, overrides, and errors that name the key."""

from __future__ import annotations

import dataclasses

import pytest

from recorder.config import MONO_DEFAULTS, VARIANTS, config_from_toml, config_to_toml, make_config
from replay.config import ConfigError, to_dict


@pytest.mark.parametrize("variant", VARIANTS)
def test_resolved_configuration_round_trips_through_toml(variant):
    cfg = make_config(variant, ["slam.Grid/CellSize=0.1", "camera.width=320", "camera.height=240"])
    text = config_to_toml(cfg)
    assert config_from_toml(text) == cfg
    assert config_to_toml(config_from_toml(text)) == text


def test_variants_are_cumulative_in_the_papers_order():
    base, bump, expand, orient = (make_config(v).explore for v in VARIANTS)
    assert not base.bump and not base.expand and not base.use_path_cost
    assert bump.bump and not bump.expand
    assert expand.bump and expand.expand and not expand.use_path_cost
    assert orient.bump and orient.expand and orient.use_path_cost
    assert base.gain_scale == 1.0 and orient.gain_scale == 0.1
    assert base.min_frontier_size == 0.75 and orient.min_frontier_size == 0.75
    assert base.preferred_frontier_size == 0.0 and orient.preferred_frontier_size == 1.0
    assert orient.orientation_scale == 10.0


def test_override_reaches_the_nested_rtabmap_key():
    cfg = make_config("base", ["slam.Grid/RangeMax=3.5", "explore.gain_scale=0.5"])
    assert cfg.slam.grid_range_max == 3.5
    assert cfg.explore.gain_scale == 0.5


def test_unknown_key_names_it_and_suggests_the_closest():
    with pytest.raises(ConfigError) as e:
        make_config("base", ["explore.gain_scal=1"])
    assert "explore.gain_scal" in str(e.value) and "gain_scale" in str(e.value)
    with pytest.raises(ConfigError) as e:
        make_config("base", ["slam.Grid/CelSize=0.1"])
    assert "Grid/CellSize" in str(e.value)
    with pytest.raises(ConfigError) as e:
        make_config("base", ["camra.width=320"])
    assert "camera" in str(e.value)


@pytest.mark.parametrize("override,needle", [
    ("camera.width=3", "[16, 1280]"),
    ("camera.width=abc", "integer"),
    ("explore.gain_scale=nan", "finite"),
    ("robot.radius=-1", "range"),
    ("planner.algorithm=dijkstra", "theta_star"),
    ("follower.look_around=2", "true or false"),
])
def test_bad_values_name_the_key_and_the_allowed_range(override, needle):
    with pytest.raises(ConfigError) as e:
        make_config("base", [override])
    key = override.split("=")[0]
    assert key in str(e.value) and needle in str(e.value)


def test_toml_file_overrides_apply(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[camera]\nwidth = 320\nheight = 240\n[slam]\n"Grid/CellSize" = 0.1\n')
    cfg = make_config("orient", toml_path=p)
    assert (cfg.camera.width, cfg.camera.height, cfg.slam.grid_cell_size) == (320, 240, 0.1)
    p.write_text("[camera]\nwidht = 320\n")
    with pytest.raises(ConfigError, match="camera.widht"):
        make_config("orient", toml_path=p)


def test_a_logs_recorded_configuration_is_what_config_show_printed_and_reruns_the_session(recorded_log, tmp_path,
                                                                                         capsys):
    """`vslam-record config show` prints the tree a session would record; `vslam-replay info LOG
    --config` prints the one it did record; given back as --config it is that session's tree."""
    from recorder.cli import main as record
    from replay.cli import main as replay
    # the shared log's settings (conftest.py): bench31/03, orient, 8 s, seed 0
    assert record(["config", "show", "--variant", "orient", "--set", "recorder.duration=8"]) == 0
    shown = capsys.readouterr().out
    assert replay(["info", str(recorded_log), "--config"]) == 0
    stored = capsys.readouterr().out
    assert stored == shown
    p = tmp_path / "from_log.toml"
    p.write_text(stored)
    assert make_config(None, toml_path=p) == make_config("orient", ["recorder.duration=8"])
    assert config_from_toml(stored) == make_config("orient", ["recorder.duration=8"])


def test_docs_configuration_md_is_generated_from_the_tree_as_it_is(tmp_path):
    """docs/configuration.md is tools/config_table.py's output: a key, default or range changed
    in the code and not in the reference fails here."""
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "configuration.md"
    r = subprocess.run([sys.executable, str(root / "tools" / "config_table.py"), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.read_text() == (root / "docs" / "configuration.md").read_text(), \
        "docs/configuration.md is stale: run tools/config_table.py -o docs/configuration.md"


def test_mono_mode_takes_its_slam_defaults_and_explicit_settings_win(tmp_path):
    rgbd = make_config("orient")
    mono = make_config("orient", ["recorder.mode=mono"])
    assert MONO_DEFAULTS, "the monocular mode has SLAM defaults of its own"
    for key, value in MONO_DEFAULTS.items():
        assert to_dict(mono.slam)[key] == value
        assert to_dict(rgbd.slam)[key] != value, f"{key}: the RGB-D default is left as it is"
    # only the keys named change
    assert dataclasses.replace(mono, slam=rgbd.slam) == dataclasses.replace(rgbd, recorder=mono.recorder)
    # an explicit --set wins over the monocular default
    assert make_config("orient", ["recorder.mode=mono", "slam.Grid/MinGroundHeight=0.12"]
                       ).slam.grid_min_obstacle_height == 0.12
    # mono named in a TOML file is the monocular mode too, and the file's own SLAM keys win
    p = tmp_path / "m.toml"
    p.write_text('[recorder]\nmode = "mono"\n')
    assert make_config("orient", toml_path=p).slam == mono.slam
    p.write_text('[recorder]\nmode = "mono"\n[slam]\n"Grid/MinGroundHeight" = 0.2\n')
    assert make_config("orient", toml_path=p).slam.grid_min_obstacle_height == 0.2
    # the resolved tree, defaults included, is what a log stores
    assert config_from_toml(config_to_toml(mono)) == mono


def test_the_planner_inflates_by_the_body_radius_unless_told_otherwise(tmp_path):
    from recorder.config import config_to_toml
    assert make_config(None, ["robot.radius=0.3"]).planner.robot_radius == 0.3
    assert make_config(None, ["robot.radius=0.3", "planner.robot_radius=0.25"]).planner.robot_radius == 0.25
    # a log's whole config.toml holds both; its planner value followed its body, so it follows the new one
    p = tmp_path / "log.toml"
    p.write_text(config_to_toml(make_config()))
    assert make_config(None, ["robot.radius=0.3"], toml_path=p).planner.robot_radius == 0.3


def test_replay_reads_a_logs_configuration_back_as_the_typed_tree():
    from replay.recorded import RecordedConfig
    cfg = make_config("base", ["camera.mount_height=1.1", "recorder.chunk_seconds=0.5", "Grid/CellSize=0.1"])
    rc = RecordedConfig.from_metadata({"config": {"toml": config_to_toml(cfg)}})
    assert (rc.camera, rc.recorder, rc.slam) == (cfg.camera, cfg.recorder, cfg.slam)
    assert rc.camera.mount_height == 1.1 and rc.slam.grid_cell_size == 0.1
    assert rc.recorded("camera.mount_height") and rc.recorded("explore.gain_scale")
    assert not rc.recorded("camera.no_such_key")


def test_a_log_from_before_a_key_existed_reads_with_that_keys_default():
    from replay.recorded import CameraConfig, RecordedConfig
    rc = RecordedConfig.from_tree({"camera": {"width": 320}, "recorder": {"variant": "bump"}})
    assert rc.camera.width == 320 and rc.recorder.variant == "bump"
    assert rc.camera.mount_height == CameraConfig().mount_height
    assert not rc.recorded("camera.mount_height") and rc.recorded("camera.width")


def test_a_replays_camera_height_is_checked_against_the_camera_sections_range():
    from replay.slam.replay import split_mount_height
    assert split_mount_height(["camera.mount_height=0.9", "Grid/CellSize=0.1"]) == (0.9, ["Grid/CellSize=0.1"])
    with pytest.raises(ConfigError, match=r"camera\.mount_height: 5\.0 is out of range \[0\.05, 3\.0\]"):
        split_mount_height(["camera.mount_height=5"])
    with pytest.raises(ConfigError, match="camera.mount_height: expected a number"):
        split_mount_height(["camera.mount_height=high"])


def test_preset_changes_name_the_keys_set_away_from_the_variants_preset():
    from recorder.config import preset_changes
    assert preset_changes(make_config("orient")) == []
    # the session's own settings and the preset's values are not changes
    assert preset_changes(make_config("base", ["recorder.mode=mono", "recorder.localisation=oracle",
                                               "recorder.duration=30", "explore.gain_scale=1.0"])) == []
    assert preset_changes(make_config("expand", ["explore.orientation_scale=4", "Odom/GuessReverse=1"])) == \
        ["explore.orientation_scale=4.0", "slam.Odom/GuessReverse=1.0"]
    # orient's own γ is its preset; the same value on base is a change
    assert preset_changes(make_config("orient", ["explore.orientation_scale=10"])) == []
    assert preset_changes(make_config("base", ["explore.orientation_scale=10"])) == ["explore.orientation_scale=10.0"]


def test_a_key_a_log_did_not_record_replays_as_the_code_that_wrote_the_log_ran():
    """An option whose default changes after logs were recorded without it: reading such a log's
    recorded section (the key missing) gives what the log's own code ran, the declared ``absent``
    value; a section that records the key, and a configuration a user writes without it, get what
    they say and the default.  The three corner and arc options of SLAM declare theirs (off)."""
    from dataclasses import dataclass

    from replay.config import from_dict, param
    from replay.recorded import RecordedConfig

    @dataclass
    class Section:
        new_rule: bool = param(True, "a rule on by default since", absent=False, key="New/Rule")
        old_rule: float = param(0.5, "a rule every log records", key="Old/Rule")

    assert from_dict(Section, {"Old/Rule": 0.4}, recorded=True) == Section(False, 0.4)
    assert from_dict(Section, {"New/Rule": True}, recorded=True) == Section(True, 0.5)
    assert from_dict(Section, {"Old/Rule": 0.4}) == Section(True, 0.4)
    old = RecordedConfig.from_tree({"slam": {"Grid/CellSize": 0.05}})
    assert not (old.slam.odom_guess_corners or old.slam.odom_planar_fallback_arc
                or old.slam.odom_feature_check_photometric)
    assert old.slam.odom_feature_check is True                       # a key without an absent value
