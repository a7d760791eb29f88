"""Fuzzing LogReader with random and mutated bytes (hypothesis, derandomised): it may raise only
the project's own errors (VslamError), never another exception, a hang or unbounded memory."""

from __future__ import annotations

import atexit
import resource
import shutil
import struct
import tempfile
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from log_samples import write_sample
from replay.errors import VslamError
from replay.log import LogReader
from replay.log.recover import recover

MAGIC = b"\x89MCAP0\r\n"
_DIR = Path(tempfile.mkdtemp(prefix="vslam-fuzz-"))
atexit.register(shutil.rmtree, _DIR, True)


def _sample(compression: str) -> bytes:
    p = _DIR / f"sample-{compression}.mcap"
    write_sample(p, frames=4, compression=compression)
    return p.read_bytes()


SAMPLES = {c: _sample(c) for c in ("zstd", "lz4", "none")}


def exercise(data: bytes) -> None:
    """Everything a command does with a log, on ``data``; only VslamError may escape."""
    p = _DIR / "fuzz.mcap"
    p.write_bytes(data)
    for validate in (True, False):   # without CRCs the damage reaches the decoders
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with LogReader(p, validate_crcs=validate) as r:
                    _ = (r.topics, r.start_ns, r.end_ns, r.complete)   # each property parses
                    r.metadata()
                    r.attachments()
                    for _ in r.messages():
                        pass
                    r.scan(skip_corrupt=True)
                    if not validate:
                        out = _DIR / "recovered.mcap"
                        recover(p, out, force=True, skip_corrupt=True)
        except VslamError:
            pass


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None, length_at: int | None,
            huge: int) -> bytes:
    b = bytearray(data)
    for pos, val in edits:
        b[pos % len(b)] = val
    if length_at is not None and len(b) > 16:   # an absurd record length where a length field may be
        i = length_at % (len(b) - 8)
        b[i:i + 8] = struct.pack("<Q", huge)
    if cut is not None:
        b = b[: cut % (len(b) + 1)]
    return bytes(b)


mutations = st.builds(
    _mutate,
    st.sampled_from(list(SAMPLES.values())),
    st.lists(st.tuples(st.integers(0, 1 << 20), st.integers(0, 255)), max_size=8),
    st.none() | st.integers(0, 1 << 20),
    st.none() | st.integers(0, 1 << 20),
    st.sampled_from([0, 1, 1 << 31, 1 << 40, (1 << 63) - 1, (1 << 64) - 1]),
)
random_bytes = st.binary(max_size=2048) | st.binary(max_size=2048).map(lambda b: MAGIC + b)

FAST = settings(max_examples=120, deadline=3000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(FAST, max_examples=1500)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@pytest.fixture(scope="module", autouse=True)
def bounded_memory():
    before = _rss_mb()
    yield
    assert _rss_mb() - before < 512, "fuzzing grew the peak RSS by more than 512 MB"


@FAST
@given(data=mutations)
def test_mutated_logs_raise_only_vslam_errors(data: bytes) -> None:
    exercise(data)


@FAST
@given(data=random_bytes)
def test_random_bytes_raise_only_vslam_errors(data: bytes) -> None:
    exercise(data)


@pytest.mark.slow
@SLOW
@given(data=mutations)
def test_many_mutated_logs_raise_only_vslam_errors(data: bytes) -> None:
    exercise(data)


@pytest.mark.slow
@SLOW
@given(data=random_bytes)
def test_many_random_byte_strings_raise_only_vslam_errors(data: bytes) -> None:
    exercise(data)
