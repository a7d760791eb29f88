"""recover gives a complete file; export gives bags that rosbags reads back unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from log_samples import write_sample
from replay.export import export_log
from replay.log import LogError, LogReader
from replay.log.recover import recover

IMAGE = "/camera/color/image_raw"


def _cut(tmp_path: Path, fraction: float = 0.6) -> tuple[Path, Path]:
    full, cut = tmp_path / "full.mcap", tmp_path / "cut.mcap"
    write_sample(full, frames=40)
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * fraction)])
    return full, cut


def test_recover_writes_a_file_with_a_full_summary(tmp_path: Path) -> None:
    _, cut = _cut(tmp_path)
    out = tmp_path / "recovered.mcap"
    report = recover(cut, out)
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = {m.name for m in reader.iter_metadata()}
        attachments = {a.name for a in reader.iter_attachments()}
    assert summary is not None and summary.statistics.message_count == report.messages > 0
    assert summary.chunk_indexes and summary.statistics.chunk_count == len(summary.chunk_indexes)
    assert {"scene", "seeds", "config", "versions", "rosbag2"} <= meta
    assert "ground_truth_map.png" in attachments
    assert not report.was_complete and report.bytes_lost > 0 and "lost" in report.describe()


def test_recovered_messages_are_the_readable_ones_bit_for_bit(tmp_path: Path) -> None:
    _, cut = _cut(tmp_path)
    out = tmp_path / "recovered.mcap"
    recover(cut, out)
    with pytest.warns(UserWarning), LogReader(cut) as a:
        before = [(m.topic, m.log_time_ns, m.value) for m in a.messages(decode="raw")]
    with LogReader(out) as b:
        after = [(m.topic, m.log_time_ns, m.value) for m in b.messages(decode="raw")]
        assert b.complete
    assert before == after


def test_recover_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    _, cut = _cut(tmp_path)
    out = tmp_path / "recovered.mcap"
    out.write_bytes(b"keep me")
    with pytest.raises(LogError, match="--force"):
        recover(cut, out)
    assert out.read_bytes() == b"keep me"
    with pytest.raises(LogError, match="in the way"):  # --force replaces only what this project wrote
        recover(cut, out, force=True)
    assert out.read_bytes() == b"keep me"
    out.unlink()
    recover(cut, out)
    recover(cut, out, force=True)
    assert out.read_bytes()[:5] == b"\x89MCAP"


def _bag_messages(path: Path) -> list[tuple[str, int, object]]:
    with AnyReader([path]) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


@pytest.mark.parametrize("to,storage,name", [("ros2", "sqlite3", "bag2"), ("ros2", "mcap", "bag2m"),
                                              ("ros1", "sqlite3", "session.bag")])
def test_exported_bag_holds_the_same_messages(tmp_path: Path, to: str, storage: str, name: str) -> None:
    log = tmp_path / "s.mcap"
    written = write_sample(log, frames=6, extra_depth_16=True)
    out = tmp_path / name
    counts = export_log(log, out, to=to, storage=storage)
    assert counts == {t: len(v) for t, v in written.items()}
    if to == "ros2":
        assert (out / "metadata.yaml").exists()
    msgs = _bag_messages(out)
    assert [(t, ts) for t, ts, _ in msgs] == sorted(((t, ts) for t, ts, _ in msgs), key=lambda x: x[1])
    by_topic: dict[str, list[object]] = {}
    for topic, ts, m in msgs:
        by_topic.setdefault(topic, []).append((ts, m))
    for topic, items in written.items():
        assert [ts for ts, _ in by_topic[topic]] == [ts for ts, _ in items]
    rgb = by_topic[IMAGE][2][1]
    assert rgb.encoding == "rgb8"
    assert np.asarray(rgb.data).tobytes() == written[IMAGE][2][1].tobytes()
    depth = by_topic["/camera/depth/image_raw"][1][1]
    assert np.asarray(depth.data).tobytes() == written["/camera/depth/image_raw"][1][1].tobytes()
    status = by_topic["/slam/status"][4][1]
    assert status.n_losses == 0 and status.n_keyframes == 1 and status.state == 1
    info = by_topic["/camera/color/camera_info"][0][1]
    assert info.width == 32


def test_failed_export_leaves_nothing_under_the_output_name(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    out = tmp_path / "out.bag"
    with pytest.raises(LogError):
        export_log(bad, out, to="ros1")
    assert list(tmp_path.iterdir()) == [bad]
