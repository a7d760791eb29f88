"""SIGKILL a recording at seeded random moments: the file is readable, recover completes it, its
messages are an exact prefix of an unkilled recording of the same seed, and at most about one
second of log time (one chunk, ``recorder.chunk_seconds``) is lost.

The time the killed process had reached is estimated from outside: each closed chunk reaches the
disk at once (the file grows), the chunk after it was open since then, and the session runs at the
real-time factor measured on the reference recording.  So reached ≈ (the first tick after the
last chunk on disk) + (kill − that growth) × factor, and loss = reached − last recovered log time.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import pytest

from rel_helpers import RECORD, REPLAY, run_cli
from recorder.session import partial_path
from replay.log import LogReader
from replay.log.recover import recover

CHUNK_S = 1.0     # recorder.chunk_seconds (default)
TICK_S = 0.1      # 10 Hz control and camera


def _argv(duration: float, out: Path) -> list[str]:
    return [RECORD, "session", "--scene", "bench31/03", "--duration", str(duration), "--seed", "0",
            "-o", str(out), "--force", "-q"]


def _record_watching(duration: float, out: Path, kill_after: float | None = None):
    """Run a session; poll the file's size; SIGKILL it ``kill_after`` s after its first byte.

    Returns (returncode, growth events [(wall s, size)], kill wall s or None).
    """
    proc = subprocess.Popen(_argv(duration, out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=dict(os.environ, OMP_NUM_THREADS="1"))
    growth: list[tuple[float, int]] = []
    first = killed = None
    size = 0
    while proc.poll() is None:
        now = time.perf_counter()
        try:  # the recording grows beside its output, and is moved into place when complete
            s = partial_path(out).stat().st_size
        except FileNotFoundError:
            s = out.stat().st_size if out.exists() else 0
        if s != size:
            size = s
            growth.append((now, s))
            first = first if first is not None else now
        if kill_after is not None and first is not None and now - first >= kill_after:
            proc.send_signal(signal.SIGKILL)
            killed = now
            break
        time.sleep(0.005)
    proc.wait(timeout=60)
    if killed is None:   # the last growth (the summary) may land after the last poll
        growth.append((time.perf_counter(), out.stat().st_size))
    return proc.returncode, growth, killed


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with LogReader(path, warn=False) as r:
        return [(m.topic, m.log_time_ns, bytes(m.value)) for m in r.messages(decode="raw")]


def _reference(tmp: Path, duration: float):
    ref = tmp / "reference.mcap"
    rc, growth, _ = _record_watching(duration, ref)
    assert rc == 0
    # the real-time factor of the recording loop: simulated seconds per wall second of writing
    factor = duration / (growth[-1][0] - growth[0][0])
    return ref, _messages(ref), factor


def _kill_once(tmp: Path, i: int, duration: float, kill_after: float, ref_msgs, factor: float) -> dict:
    rc, growth, killed = _record_watching(duration, tmp / f"killed-{i}.mcap", kill_after)
    log = partial_path(tmp / f"killed-{i}.mcap")   # what the killed session had recorded
    assert killed is not None and rc == -signal.SIGKILL, "the session ended before the kill"
    # readable as it is, by the reader and by `vslam-replay info`
    o = run_cli(REPLAY, ["info", str(log), "--json"])
    assert o.rc == 0 and "Traceback" not in o.err, o.err
    info = json.loads(o.out.strip().splitlines()[-1])
    assert info["complete"] is False
    # recover yields a complete file holding an exact prefix of the unkilled recording's messages
    fixed = tmp / f"recovered-{i}.mcap"
    recover(log, fixed)
    with LogReader(fixed) as r:
        assert r.complete
    got = _messages(fixed)
    assert got == ref_msgs[: len(got)], "recovered messages are not a prefix of the reference"
    last = max((t for _, t, _ in got), default=0) / 1e9
    # the last growth before the kill: the last closed chunk, written when the tick after it began
    on_disk = [(w, s) for w, s in growth if w <= killed]
    t_grow = on_disk[-1][0]
    chunked = bool(got) and len(got) > 2   # more than the t=0 static messages
    reached = (last + TICK_S if chunked else 0.0) + (killed - t_grow) * factor
    return {"kill_after_s": round(kill_after, 3), "recovered_s": round(last, 3),
            "messages": len(got), "reached_s": round(reached, 3), "lost_s": round(reached - last, 3)}


def _kill_at_random(tmp: Path, n: int, duration: float, seed: int) -> list[dict]:
    ref, ref_msgs, factor = _reference(tmp, duration)
    span = duration / factor                      # wall seconds from the first byte to the end
    rng = random.Random(seed)
    moments = sorted(rng.uniform(0.05, 0.7) * span for _ in range(n))
    rows = [_kill_once(tmp, i, duration, m, ref_msgs, factor) for i, m in enumerate(moments)]
    print(f"\nreal-time factor {factor:.2f}; kills (wall s after the first byte → lost log s):")
    for r in rows:
        print("  " + json.dumps(r))
    lost = sorted(r["lost_s"] for r in rows)
    print(f"lost: min {lost[0]:.2f} s, median {lost[len(lost) // 2]:.2f} s, max {lost[-1]:.2f} s")
    return rows


def _assert_bounded(rows: list[dict]) -> None:
    # one open chunk (≤ chunk_seconds) plus the tick in progress; 0.3 s for the estimate's noise
    for r in rows:
        assert r["lost_s"] <= CHUNK_S + TICK_S + 0.3, r


# Both slow (SIGKILL runs of the console script, over 10 s each); the default run kills a recording
# in tests/test_session.py and a log writer in tests/test_log_writer_reader.py.
@pytest.mark.slow
def test_a_recording_killed_at_two_random_moments_loses_at_most_a_chunk(tmp_path: Path) -> None:
    _assert_bounded(_kill_at_random(tmp_path, 2, duration=6.0, seed=1))


@pytest.mark.slow
def test_a_recording_killed_at_ten_random_moments_loses_at_most_a_chunk(tmp_path: Path) -> None:
    _assert_bounded(_kill_at_random(tmp_path, 10, duration=15.0, seed=10))
