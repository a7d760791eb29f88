"""LogWriter and LogReader: determinism, chunking, time windows, unfinished and damaged files."""

from __future__ import annotations

import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter

from log_samples import write_sample
from replay.log import (CorruptLogError, IncompleteLogWarning, LogError, LogReader, LogWriter,
                        MissingTopicsError, NotMcapError, ProfileError)
from replay.log.reader import check_file

IMAGE = "/camera/color/image_raw"


def test_same_messages_give_the_same_bytes(tmp_path: Path) -> None:
    write_sample(tmp_path / "a.mcap", frames=12, seed=3)
    write_sample(tmp_path / "b.mcap", frames=12, seed=3)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    # the writer thread is an optimisation only: writing inline gives the same file
    write_sample(tmp_path / "c.mcap", frames=12, seed=3, background=False)
    assert (tmp_path / "c.mcap").read_bytes() == (tmp_path / "a.mcap").read_bytes()


def test_file_has_ros2_profile_statistics_and_rosbag2_metadata(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    written = write_sample(path, frames=6)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == sum(len(v) for v in written.values())
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name for a in reader.iter_attachments()}
    assert "offered_qos_profiles" in next(iter(summary.channels.values())).metadata
    rosbag2 = meta["rosbag2"]["serialized_metadata"]
    assert "storage_identifier: mcap" in rosbag2 and "message_count:" in rosbag2
    assert {"scene", "seeds", "config", "versions"} <= set(meta)
    assert attachments == {"scene.json", "config.toml", "ground_truth_map.png"}


def test_a_chunk_closes_at_least_every_second_of_log_time(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    write_sample(path, frames=50, period_ns=100_000_000)  # 4.9 s
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 5
    assert all(c.message_end_time - c.message_start_time < 1_000_000_000 for c in chunks)
    assert {c.compression for c in chunks} == {"zstd"}


KILLED_WRITER = """
import os, signal, sys
import numpy as np
from replay.log import LogWriter
w = LogWriter(sys.argv[1])
rng = np.random.default_rng(0)
for i in range(45):
    w.write("/camera/color/image_raw", rng.integers(0, 256, (24, 32, 3), dtype=np.uint8), i * 100_000_000)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_sigkilled_writer_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(path)], capture_output=True)
    assert proc.returncode == -signal.SIGKILL
    with pytest.warns(IncompleteLogWarning):
        log = LogReader(path)
    with log:
        times = [m.log_time_ns for m in log.messages(IMAGE)]
    assert not log.complete
    assert times == [i * 100_000_000 for i in range(len(times))]
    assert times[-1] >= 4.4e9 - 1e9  # the last frame was at 4.4 s


def test_time_window_selects_half_open_interval(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    write_sample(path, frames=30)
    with LogReader(path) as log:
        times = [m.log_time_ns for m in log.messages(IMAGE, start_ns=1_000_000_000, end_ns=2_000_000_000)]
        both = {m.topic for m in log.messages([IMAGE, "/slam/status"], end_ns=1)}
    assert times == [t * 100_000_000 for t in range(10, 20)]
    assert both == {IMAGE, "/slam/status"}


def test_reader_reports_topics_duration_and_session_metadata(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    write_sample(path, frames=11)
    with LogReader(path, required_topics=[IMAGE, "/slam/status"]) as log:
        assert log.complete and log.duration_s == pytest.approx(1.0)
        assert log.topics[IMAGE].msgtype == "sensor_msgs/msg/Image" and log.topics[IMAGE].count == 11
        assert log.metadata()["seeds"] == {"scene": "7", "session": "0"}
        assert log.attachments()["ground_truth_map.png"].data.startswith(b"\x89PNG")
        assert log.camera().width == 32


def _truncate(src: Path, dst: Path, fraction: float) -> None:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])


def test_truncated_log_yields_all_complete_chunks_with_a_warning(tmp_path: Path) -> None:
    full, cut = tmp_path / "full.mcap", tmp_path / "cut.mcap"
    write_sample(full, frames=40)
    _truncate(full, cut, 0.6)
    with LogReader(full) as log:
        all_times = [m.log_time_ns for m in log.messages(IMAGE)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with LogReader(cut) as log:
            times = [m.log_time_ns for m in log.messages(IMAGE)]
            report = log.scan()
    assert any(issubclass(w.category, IncompleteLogWarning) for w in caught)
    assert 0 < len(times) < len(all_times) and times == all_times[: len(times)]
    assert report.truncated_at is not None and report.bytes_lost > 0
    # the lost part is at most the open chunk: about one second of log
    assert all_times[-1] - times[-1] <= 0.4 * 4e9 + 1.1e9


def test_missing_required_topic_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    write_sample(path, frames=2)
    with pytest.raises(MissingTopicsError, match="/camera/imu"):
        LogReader(path, required_topics=["/camera/imu"])


def test_non_mcap_empty_missing_and_directory_are_clear_errors(tmp_path: Path) -> None:
    (tmp_path / "x.txt").write_text("hello, not mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(NotMcapError, match="not an MCAP"):
        check_file(tmp_path / "x.txt")
    with pytest.raises(NotMcapError, match="empty"):
        check_file(tmp_path / "empty.mcap")
    with pytest.raises(LogError, match="no such file"):
        LogReader(tmp_path / "nope.mcap")
    with pytest.raises(LogError, match="directory"):
        LogReader(tmp_path)


def test_wrong_profile_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "ros1.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros1", library="test")
        w.finish()
    with pytest.raises(ProfileError, match="ros1"):
        LogReader(path)


def corrupt_a_chunk(src: Path, dst: Path) -> None:
    """Flip bytes in the middle of the second chunk's compressed data."""
    with open(src, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(src.read_bytes())
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[mid: mid + 16] = bytes(b ^ 0xFF for b in data[mid: mid + 16])
    dst.write_bytes(bytes(data))


def test_corrupt_chunk_is_an_error_not_garbage(tmp_path: Path) -> None:
    full, bad = tmp_path / "full.mcap", tmp_path / "bad.mcap"
    write_sample(full, frames=30)
    corrupt_a_chunk(full, bad)
    with LogReader(bad) as log, pytest.raises(CorruptLogError, match="chunk|CRC"):
        list(log.messages())
    with LogReader(bad) as log, pytest.raises(CorruptLogError):
        log.scan()


def test_crc_failure_of_an_intact_zstd_chunk_is_reported(tmp_path: Path) -> None:
    # uncompressed chunks: flipped bytes still "decompress", so only the CRC catches them
    full, bad = tmp_path / "full.mcap", tmp_path / "bad.mcap"
    write_sample(full, frames=30, compression="none")
    corrupt_a_chunk(full, bad)
    with LogReader(bad) as log, pytest.raises(CorruptLogError, match="CRC"):
        log.scan()
    with LogReader(bad) as log, pytest.raises(CorruptLogError, match="CRC"):
        list(log.messages())


def _mcap_messages(path: Path, topics, start, end) -> list[tuple[str, int, bytes]]:
    from mcap.reader import SeekingReader
    with open(path, "rb") as f:
        tp = [topics] if isinstance(topics, str) else topics
        return [(ch.topic, m.log_time, bytes(m.data))
                for _, ch, m in SeekingReader(f).iter_messages(topics=tp, starting_at=start, ending_before=end)]


def _ours(path: Path, topics, start, end) -> list[tuple[str, int, bytes]]:
    with LogReader(path) as log:
        return [(m.topic, m.log_time_ns, bytes(m.value))
                for m in log.messages(topics, start_ns=start, end_ns=end, decode="raw")]


def test_reader_yields_what_the_mcap_reader_yields_for_every_filter(tmp_path: Path) -> None:
    # the reader parses the recorder's sequential chunks itself: same messages, same order
    path = tmp_path / "s.mcap"
    write_sample(path, frames=40)
    with open(path, "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) >= 3
    with LogReader(path) as log:
        topics = sorted(log.topics)
    for sel, start, end in [(None, None, None), ([IMAGE, topics[0]], None, None), (None, 1_050_000_000, 2_300_000_000),
                            (IMAGE, 2_000_000_000, None), (topics[-1], None, 1_000_000_000), (None, 5, 5)]:
        ref = _mcap_messages(path, sel, start, end)
        assert _ours(path, sel, start, end) == ref
    assert len(_ours(path, None, None, None)) > 40


def test_chunks_from_other_writers_come_out_in_log_time_order(tmp_path: Path) -> None:
    def write(path: Path, times: list[int], chunk_size: int) -> None:
        with open(path, "wb") as f:
            w = McapWriter(f, chunk_size=chunk_size)
            w.start(profile="ros2", library="another tool")
            sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
            cid = w.register_channel("/chatter", "cdr", sid)
            for k, t in enumerate(times):
                w.add_message(cid, log_time=t, data=bytes([k]) * 9, publish_time=t)
            w.finish()

    overlapping, unsorted = tmp_path / "overlap.mcap", tmp_path / "unsorted.mcap"
    write(overlapping, [0, 20, 40, 10, 30, 50, 30], chunk_size=1)   # one chunk per message
    write(unsorted, [30, 10, 20, 10], chunk_size=1 << 20)           # one chunk, out of order
    for path in (overlapping, unsorted):
        ours = _ours(path, None, None, None)
        assert [t for _, t, _ in ours] == sorted(t for _, t, _ in ours)
        assert ours == _mcap_messages(path, None, None, None)
        assert _ours(path, None, 10, 31) == _mcap_messages(path, None, 10, 31)


def test_log_time_must_not_run_backwards(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "s.mcap") as w:
        w.write(IMAGE, np.zeros((2, 2, 3), np.uint8), 10)
        with pytest.raises(LogError, match="backwards"):
            w.write(IMAGE, np.zeros((2, 2, 3), np.uint8), 5)


def test_writer_exception_still_leaves_a_complete_file(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    with pytest.raises(RuntimeError):
        with LogWriter(path) as w:
            w.write(IMAGE, np.zeros((2, 2, 3), np.uint8), 0)
            raise RuntimeError("simulator crashed")
    with LogReader(path) as log:
        assert log.complete and log.topics[IMAGE].count == 1


def test_a_log_cut_anywhere_in_its_summary_reads_as_incomplete_not_corrupt(tmp_path):
    """A tail torn inside the summary section (say a summary offset record) is an unfinished
    file, whatever the byte: every message before it is read, none is reported corrupt."""
    import warnings as _w

    from log_samples import write_sample
    from replay.log import LogReader
    src = tmp_path / "s.mcap"
    write_sample(src, frames=5)
    data = src.read_bytes()
    with LogReader(src) as r:
        n = sum(1 for _ in r.messages())
    cut = tmp_path / "cut.mcap"
    for k in range(1, 400):
        cut.write_bytes(data[:-k])
        with _w.catch_warnings():
            _w.simplefilter("ignore")
            with LogReader(cut) as r:
                got = sum(1 for _ in r.messages())
        assert got == n, k
