"""Every message type of the log round-trips through CDR, and other tools decode it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from log_samples import CAMERA, sample_values, write_sample
from replay.grid import OccupancyGrid
from replay.log import LogReader, typestore
from replay.log.fastcdr import image_cdr, image_from_cdr
from replay.log.messages import from_ros, image_encoding, msgtype_of, to_ros


def roundtrip(value: object, msgtype: str | None = None) -> object:
    msgtype = msgtype or msgtype_of(value)
    store = typestore()
    raw = store.serialize_cdr(to_ros(value, msgtype, 1_500_000_000, "frame"), msgtype)
    return from_ros(store.deserialize_cdr(raw, msgtype), msgtype)


def assert_same(a: object, b: object) -> None:
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes()
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
    elif hasattr(a, "__dataclass_fields__"):
        assert type(a) is type(b)
        for name in a.__dataclass_fields__:
            x, y = getattr(a, name), getattr(b, name)
            if isinstance(x, np.ndarray) and x.dtype.kind == "f":
                np.testing.assert_allclose(y, x, atol=1e-12)
            elif isinstance(x, float):
                assert y == pytest.approx(x, abs=1e-12)
            else:
                assert_same(x, y)
    else:
        assert a == b


@pytest.mark.parametrize("topic", list(sample_values(0, np.random.default_rng(0))))
def test_every_topic_value_roundtrips_through_cdr(topic: str) -> None:
    value = sample_values(3, np.random.default_rng(1))[topic]
    assert_same(value, roundtrip(value))


@settings(max_examples=25, deadline=None)
@given(hnp.arrays(st.sampled_from([np.uint8, np.float32, np.uint16]),
                  st.tuples(st.integers(1, 9), st.integers(1, 9))))
def test_images_roundtrip_bit_for_bit(img: np.ndarray) -> None:
    # float32 NaN and -0.0 included: depth must reach replay exactly as SLAM saw it
    if img.dtype == np.uint8:
        img = np.stack([img] * 3, axis=-1)
    back = roundtrip(img)
    assert back.dtype == img.dtype and back.shape == img.shape and back.tobytes() == img.tobytes()


@settings(max_examples=40, deadline=None)
@given(hnp.arrays(st.sampled_from([np.uint8, np.float32, np.uint16]),
                  st.tuples(st.integers(1, 9), st.integers(1, 9))),
       st.integers(0, 2**40), st.text(max_size=7))
def test_fast_image_encoder_writes_the_typestores_bytes(img: np.ndarray, stamp_ns: int, frame_id: str) -> None:
    # the recorder's image path skips the generic serializer: its bytes must be the same
    if img.dtype == np.uint8:
        img = np.stack([img] * 3, axis=-1)
    ref = bytes(typestore().serialize_cdr(to_ros(img, "sensor_msgs/msg/Image", stamp_ns, frame_id),
                                          "sensor_msgs/msg/Image"))
    assert image_cdr(img, stamp_ns, frame_id) == ref


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["rgb8", "32FC1", "16UC1", "mono8"]), st.integers(1, 7), st.integers(1, 7),
       st.integers(0, 5), st.booleans(), st.integers(0, 2**40), st.text(max_size=7), st.integers(0, 2**32 - 1))
def test_fast_image_decoder_gives_what_the_typestore_path_gives(encoding, h, w, pad, bigendian, stamp_ns,
                                                                 frame_id, seed) -> None:
    # replay reads every image through the direct decoder: padded rows and big-endian
    # pixels, which other tools may write, must come out as rosbags + decode_image give them
    from replay.log.messages import _IMAGE_ENCODINGS, _header, _m

    dtype, ch = _IMAGE_ENCODINGS[encoding]
    step = w * ch * dtype.itemsize + pad
    data = np.random.default_rng(seed).integers(0, 256, h * step, dtype=np.uint8)
    msg = _m()["sensor_msgs/msg/Image"](header=_header(stamp_ns, frame_id), height=h, width=w,
                                         encoding=encoding, is_bigendian=int(bigendian), step=step, data=data)
    store = typestore()
    raw = bytes(store.serialize_cdr(msg, "sensor_msgs/msg/Image"))
    ref = from_ros(store.deserialize_cdr(raw, "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image")
    got = image_from_cdr(raw)
    assert got.dtype == ref.dtype and got.shape == ref.shape
    assert got.tobytes() == ref.tobytes()


def test_fast_image_decoder_refuses_every_truncation() -> None:
    raw = image_cdr(np.arange(12, dtype=np.uint16).reshape(3, 4), 5, "camera")
    image_from_cdr(raw)
    for n in range(len(raw)):
        with pytest.raises(ValueError):
            image_from_cdr(raw[:n])


def test_image_encodings_follow_ros_names() -> None:
    assert image_encoding(np.zeros((2, 2, 3), np.uint8)) == "rgb8"
    assert image_encoding(np.zeros((2, 2), np.float32)) == "32FC1"
    assert image_encoding(np.zeros((2, 2), np.uint16)) == "16UC1"


def test_camera_info_carries_the_pinhole_model() -> None:
    assert roundtrip(CAMERA) == CAMERA


def test_occupancy_grid_keeps_rows_along_y() -> None:
    data = np.array([[0, 100, -1], [100, 0, 0]], np.int8)
    back = roundtrip(OccupancyGrid(data, 0.05, (1.0, -2.0)))
    assert back.data.tolist() == data.tolist() and back.origin == (1.0, -2.0) and back.resolution == 0.05


def _rosbags_messages(path: Path) -> list[tuple[str, object]]:
    from rosbags.highlevel import AnyReader
    with AnyReader([path]) as reader:
        return [(c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages()]


def test_log_opens_with_rosbags_anyreader_and_every_message_decodes(tmp_path: Path) -> None:
    path = tmp_path / "session.mcap"
    written = write_sample(path, frames=5, extra_depth_16=True)
    msgs = _rosbags_messages(path)
    assert len(msgs) == sum(len(v) for v in written.values())
    status = [m for t, m in msgs if t == "/slam/status"]
    assert status[1].__msgtype__ == "vslam_explore_msgs/msg/SlamStatus" and status[1].state == 1


def test_log_decodes_with_mcap_ros2_decoder(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = tmp_path / "session.mcap"
    written = write_sample(path, frames=5)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = [(c.topic, schema.encoding, m) for schema, c, _, m in reader.iter_decoded_messages()]
    assert len(decoded) == sum(len(v) for v in written.values())
    assert {enc for _, enc, _ in decoded} == {"ros2msg"}
    depth = next(m for t, _, m in decoded if t == "/camera/depth/image_raw")
    assert depth.encoding == "32FC1" and depth.width == 32
    status = [m for t, _, m in decoded if t == "/slam/status"]
    assert status[0].state == 2 and status[4].n_keyframes == 1


def test_reader_gives_back_the_written_values(tmp_path: Path) -> None:
    path = tmp_path / "session.mcap"
    written = write_sample(path, frames=4, extra_depth_16=True)
    with LogReader(path) as log:
        got: dict[str, list[tuple[int, object]]] = {}
        for m in log.messages():
            got.setdefault(m.topic, []).append((m.log_time_ns, m.value))
    for topic, items in written.items():
        assert [t for t, _ in got[topic]] == [t for t, _ in items]
        if topic != "/tf_static":
            for (_, a), (_, b) in zip(items, got[topic]):
                assert_same(a, b)


def _random_matrix(rng: np.random.Generator) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * rng.uniform(0, 3)).as_matrix()
    M[:3, 3] = rng.normal(size=3) * 5
    return M


@pytest.mark.parametrize("seed", range(6))
def test_fast_encoders_write_the_typestores_bytes(seed: int) -> None:
    # the recorder's per-tick messages skip the generic serializer: same bytes or a broken log
    from replay.camera import PinholeCamera
    from replay.log import types as T
    from replay.log.fastcdr import FAST, fast_cdr
    from replay.log.messages import Odometry, Pose, Transform

    rng = np.random.default_rng(seed)
    names = ["", "map", "base_link", "camera_color_optical_frame", "é"]
    frame = lambda: names[rng.integers(len(names))]  # noqa: E731
    values = {
        T.TF: [Transform(frame(), frame(), _random_matrix(rng)) for _ in range(int(rng.integers(0, 4)))],
        T.POSE_STAMPED: Pose(_random_matrix(rng), frame()),
        T.ODOMETRY: Odometry(_random_matrix(rng), frame(), frame(), float(rng.normal()), float(rng.normal())),
        T.CAMERA_INFO: PinholeCamera.from_hfov(int(rng.integers(16, 640)), int(rng.integers(12, 480)),
                                               float(rng.uniform(40, 120))),
        T.IMAGE: rng.integers(0, 256, (int(rng.integers(1, 9)), int(rng.integers(1, 9)), 3), dtype=np.uint8),
    }
    assert set(values) == set(FAST)
    stamp = int(rng.integers(0, 2**40))
    for msgtype, value in values.items():
        fid = frame()
        ref = bytes(typestore().serialize_cdr(to_ros(value, msgtype, stamp, fid), msgtype))
        assert fast_cdr(value, msgtype, stamp, fid) == ref, msgtype


def test_every_topic_a_session_writes_is_in_the_topic_table_with_its_type_and_frame(recorded_log):
    """The topic table (replay.log.types.TOPICS) is the log's schema: a recorded session
    writes no topic outside it, each with the table's type, and every stamped message in
    the table's frame (the ground truth in ``world``, SLAM's outputs in ``map``)."""
    from replay.log import LogReader
    from replay.log.types import TOPICS
    with LogReader(recorded_log) as r:
        assert set(r.topics) <= set(TOPICS), set(r.topics) - set(TOPICS)
        for topic, info in r.topics.items():
            assert info.msgtype == TOPICS[topic].msgtype, topic
        seen = set()
        for m in r.messages(decode="ros"):
            header = getattr(m.value, "header", None)
            if header is not None and TOPICS[m.topic].frame_id:
                assert header.frame_id == TOPICS[m.topic].frame_id, (m.topic, header.frame_id)
                seen.add(m.topic)
    assert {"/ground_truth/pose", "/ground_truth/map", "/slam/odom", "/camera/color/image_raw"} <= seen
