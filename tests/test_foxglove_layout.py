"""The Foxglove layout in docs/foxglove: it imports, and everything it names is in our logs.

Shape: the file Foxglove's "Export layout" writes (``configById``, ``globalVariables``,
``userNodes``, ``playbackConfig`` and ``layout``, a mosaic tree of ``Type!id`` panel ids).
Every topic a panel names must be one of ``replay.log.types.TOPICS`` with a message type
that panel can show, and every message path a Plot draws must reach a numeric field of
that type (checked against the log's own typestore).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rosbags.interfaces import Nodetype

from replay.log.types import (CAMERA_INFO, IMAGE, MARKER_ARRAY, OCCUPANCY_GRID, PATH,
                              POSE_STAMPED, TOPICS, typestore)

LAYOUT = Path(__file__).resolve().parent.parent / "docs" / "foxglove" / "vslam-explore-layout.json"

EXPORT_KEYS = {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}

# what each panel renders from our types (the 3D panel draws no nav_msgs/Odometry: the
# SLAM pose reaches it through /tf as the base_link frame)
THREE_D_TYPES = {OCCUPANCY_GRID, PATH, MARKER_ARRAY, POSE_STAMPED}
IMAGE_TYPES = {IMAGE}
CALIBRATION_TYPES = {CAMERA_INFO}

NUMERIC = {"bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32",
           "int64", "uint64", "float32", "float64"}

# frames our logs hold: the topics' default frames plus the tf tree
# (world -> map static, map -> odom -> base_link, base_link -> camera optical frame)
FRAMES = {spec.frame_id for spec in TOPICS.values() if spec.frame_id} | {
    "world", "map", "odom", "base_link"}


@pytest.fixture(scope="module")
def layout() -> dict:
    return json.loads(LAYOUT.read_text(encoding="utf-8"))


def _mosaic_ids(node) -> list[str]:
    """The panel ids of a mosaic tree: a leaf is an id, a split has first/second."""
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict), node
    assert node["direction"] in ("row", "column"), node
    if "splitPercentage" in node:
        assert 0 < node["splitPercentage"] < 100, node
    return _mosaic_ids(node["first"]) + _mosaic_ids(node["second"])


def _all_panel_ids(layout: dict) -> list[str]:
    """Ids in the top-level tree and in any Tab panel's tabs."""
    ids = _mosaic_ids(layout["layout"])
    for pid, cfg in layout["configById"].items():
        if pid.startswith("Tab!"):
            for tab in cfg.get("tabs", []):
                if tab.get("layout") is not None:
                    ids += _mosaic_ids(tab["layout"])
    return ids


def _panels(layout: dict, kind: str) -> dict[str, dict]:
    return {pid: cfg for pid, cfg in layout["configById"].items() if pid.split("!", 1)[0] == kind}


def _split_path(path: str) -> tuple[str, list[str]]:
    """A Foxglove message path ``/topic.a.b`` as (topic, [a, b]); the longest known topic wins."""
    topics = [t for t in TOPICS if path.startswith(t + ".")]
    assert topics, f"{path!r} names no topic of TOPICS"
    topic = max(topics, key=len)
    return topic, path[len(topic) + 1:].split(".")


def _field_type(msgtype: str, fields: list[str]) -> str:
    """The ROS base type a field path of ``msgtype`` ends at (AssertionError if it does not exist)."""
    defs = typestore().fielddefs
    current = msgtype
    for i, name in enumerate(fields):
        members = dict(defs[current][1])
        assert name in members, f"{msgtype} has no field {'.'.join(fields[:i + 1])}"
        nodetype, spec = members[name]
        if nodetype == Nodetype.NAME:
            current = spec
        elif nodetype == Nodetype.BASE:
            assert i == len(fields) - 1, f"{'.'.join(fields[:i + 1])} of {msgtype} is a {spec[0]}"
            return spec[0]
        else:
            raise AssertionError(f"{'.'.join(fields[:i + 1])} of {msgtype} is an array or sequence")
    raise AssertionError(f"{'.'.join(fields)} of {msgtype} is a message, not a value")


def test_parses_as_an_exported_layout(layout):
    assert set(layout) == EXPORT_KEYS
    assert isinstance(layout["configById"], dict) and layout["configById"]
    assert layout["globalVariables"] == {} and layout["userNodes"] == {}
    assert layout["playbackConfig"]["speed"] > 0


def test_file_is_deterministic_pretty_json(layout):
    text = LAYOUT.read_text(encoding="utf-8")
    assert text == json.dumps(layout, indent=2, sort_keys=True) + "\n"


def test_mosaic_and_configs_name_the_same_panels(layout):
    ids = _all_panel_ids(layout)
    assert len(ids) == len(set(ids)), "a panel id appears twice in the layout tree"
    assert set(ids) == set(layout["configById"])
    for pid in ids:
        kind, _, suffix = pid.partition("!")
        assert kind and suffix, f"panel id {pid!r} is not Type!id"


def test_has_the_panels_we_promise(layout):
    assert len(_panels(layout, "3D")) == 1
    images = {cfg["imageMode"]["imageTopic"] for cfg in _panels(layout, "Image").values()}
    assert images == {"/camera/color/image_raw", "/camera/depth/image_raw"}
    plotted = {p["value"] for cfg in _panels(layout, "Plot").values() for p in cfg["paths"]}
    assert {"/cmd_vel.linear.x", "/cmd_vel.angular.z", "/slam/status.fitness"} <= plotted


def test_3d_topics_are_ours_and_drawable(layout):
    (cfg,) = _panels(layout, "3D").values()
    assert cfg["followTf"] in FRAMES
    shown = {t for t, s in cfg["topics"].items() if s.get("visible")}
    assert {"/slam/map", "/ground_truth/map", "/plan", "/explore/frontiers", "/explore/goal",
            "/ground_truth/pose"} <= shown
    for topic in cfg["topics"]:
        assert topic in TOPICS, topic
        assert TOPICS[topic].msgtype in THREE_D_TYPES, (topic, TOPICS[topic].msgtype)
    for key in cfg.get("transforms", {}):
        assert key.startswith("frame:") and key[len("frame:"):] in FRAMES, key
    for layer in cfg.get("layers", {}).values():
        assert layer["layerId"].startswith("foxglove."), layer


def test_image_topics_are_images(layout):
    for pid, cfg in _panels(layout, "Image").items():
        mode = cfg["imageMode"]
        assert TOPICS[mode["imageTopic"]].msgtype in IMAGE_TYPES, pid
        if "calibrationTopic" in mode:
            assert TOPICS[mode["calibrationTopic"]].msgtype in CALIBRATION_TYPES, pid
    depth = [c["imageMode"] for c in _panels(layout, "Image").values()
             if c["imageMode"]["imageTopic"] == "/camera/depth/image_raw"]
    assert depth and depth[0]["colorMode"] == "colormap" and depth[0]["colorMap"] in ("turbo", "rainbow")


def test_plot_paths_reach_numeric_fields(layout):
    for pid, cfg in _panels(layout, "Plot").items():
        assert cfg["paths"], pid
        for series in cfg["paths"]:
            for key in ("value", "xValuePath"):
                if key not in series:
                    continue
                topic, fields = _split_path(series[key])
                assert _field_type(TOPICS[topic].msgtype, fields) in NUMERIC, (pid, series[key])
            assert series["enabled"] is True, (pid, series)
        if cfg.get("xAxisVal") == "custom":
            assert all("xValuePath" in s for s in cfg["paths"]) or "xAxisPath" in cfg, pid


def test_every_named_topic_is_in_topics(layout):
    """No panel names a topic our logs lack (a renamed topic would leave a panel empty)."""
    named: set[str] = set()
    for pid, cfg in layout["configById"].items():
        kind = pid.split("!", 1)[0]
        if kind == "3D":
            named |= set(cfg["topics"])
        elif kind == "Image":
            named |= {v for k, v in cfg["imageMode"].items() if k.endswith("Topic")}
        elif kind == "Plot":
            named |= {_split_path(s[k])[0] for s in cfg["paths"] for k in ("value", "xValuePath") if k in s}
    assert named and named <= set(TOPICS), named - set(TOPICS)
