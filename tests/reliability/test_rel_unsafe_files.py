"""Unsafe inputs: a depth checkpoint holding a malicious pickle is refused, never executed; an MCAP
with huge or hostile metadata and attachments (oversized records, names with path separators) is
handled without writing outside the output folder."""

from __future__ import annotations

import importlib.util
import os
import pickle
from pathlib import Path

import pytest

from rel_helpers import assert_user_error, leftovers, run_inproc
from recorder.cli import main as record_main
from replay.cli import main as replay_main

HAS_DEPTH = importlib.util.find_spec("replay.depth.checkpoint") is not None


class _Payload:
    """Unpickling this creates the folder ``marker``: proof that the pickle was executed."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (str(self.marker),))


@pytest.fixture(scope="module")
def evil(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    pytest.importorskip("torch")
    if not HAS_DEPTH:
        pytest.skip("replay.depth is not there yet")
    import torch
    d = tmp_path_factory.mktemp("evil")
    marker = d / "PWNED"
    zipped, legacy = d / "zipped.pt", d / "legacy.pt"
    torch.save({"format": "vslam-depth-checkpoint", "version": 1, "state_dict": _Payload(marker)}, zipped)
    legacy.write_bytes(pickle.dumps({"format": "vslam-depth-checkpoint", "x": _Payload(marker)}))
    return {"zipped": zipped, "legacy": legacy, "marker": marker}


@pytest.fixture(scope="module")
def pairs(recorded_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not HAS_DEPTH:
        pytest.skip("replay.depth is not there yet")
    out = tmp_path_factory.mktemp("pairs") / "pairs"
    from replay.depth.dataset import write_dataset
    write_dataset([str(recorded_log)], str(out), stride=5, val_scenes=[], test_scenes=[], val_frac=0.0,
                  test_frac=0.0)
    return out


@pytest.mark.parametrize("kind", ["zipped", "legacy"])
def test_the_checkpoint_loader_refuses_a_malicious_pickle(kind, evil) -> None:
    from replay.depth.checkpoint import load_checkpoint
    from replay.errors import VslamError
    with pytest.raises(VslamError, match="refused|not a torch checkpoint"):
        load_checkpoint(evil[kind])
    assert not evil["marker"].exists()


@pytest.mark.parametrize("kind", ["zipped", "legacy"])
@pytest.mark.parametrize("command", ["slam", "session", "eval-depth", "train-depth"])
def test_every_command_that_loads_a_checkpoint_refuses_a_malicious_pickle(command, kind, evil, recorded_log,
                                                                          tmp_path, capsys, request) -> None:
    ckpt = str(evil[kind])
    out = tmp_path / "out"
    if command == "session":
        o = run_inproc(record_main, ["session", "--scene", "bench31/03", "--mode", "mono", "--depth-model", ckpt,
                                     "--duration", "1", "-o", str(out)], capsys)
    elif command == "slam":
        o = run_inproc(replay_main, ["slam", str(recorded_log), "--depth", f"net:{ckpt}", "-o", str(out)], capsys)
    else:
        data = str(request.getfixturevalue("pairs"))
        args = (["eval-depth", data, ckpt, "--split", "train", "--device", "cpu"] if command == "eval-depth" else
                ["train-depth", data, "--init", ckpt, "-o", str(out), "--epochs", "1", "--device", "cpu"])
        o = run_inproc(replay_main, args, capsys)
    assert_user_error(o, Path(ckpt).name)
    assert not evil["marker"].exists(), "the pickle was executed"
    assert leftovers(tmp_path, "out") == []


# --- hostile MCAP records ---------------------------------------------------------------------

HOSTILE_NAMES = ["../../escape.txt", "/tmp/vslam-escape-absolute.txt", "a/b/../../../c.png", "..", "",
                 "con\x00trol\n", "ünïcødé.json"]


@pytest.fixture(scope="module")
def hostile_log(recorded_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The recorded session plus oversized and oddly named metadata and attachments."""
    from mcap.records import Attachment, Channel, Message, Metadata, Schema

    from replay.log import LogReader, LogWriter
    out = tmp_path_factory.mktemp("hostile") / "hostile.mcap"
    rng = __import__("numpy").random.default_rng(0)
    with LogReader(recorded_log) as r, LogWriter(out) as w:
        schemas, topics = {}, {}
        for rec in r.records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                s = schemas[rec.schema_id]
                w.register(rec.topic, s.name, schema=(s.encoding, s.data), channel_metadata=rec.metadata)
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message):
                w.write_raw(topics[rec.channel_id], rec.data, rec.log_time)
            elif isinstance(rec, Metadata) and rec.name != "rosbag2":
                w.add_metadata(rec.name, rec.metadata)
            elif isinstance(rec, Attachment):
                w.add_attachment(rec.name, rec.media_type, rec.data, rec.log_time)
        for name in HOSTILE_NAMES:
            w.add_attachment(name, "../../application/x-evil", b"evil", 0)
            w.add_metadata(name, {name: name, "../k": "v"})
        w.add_attachment("huge.bin", "application/octet-stream", rng.bytes(24 << 20), 0)   # 24 MB
        w.add_metadata("huge", {"v": "x" * (8 << 20)})                                     # 8 MB
    return out


def _tree(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


@pytest.mark.parametrize("command", ["info", "info-json", "recover", "export-ros1", "export-ros2", "slam",
                                     "eval", "dataset"])
def test_hostile_metadata_and_attachments_write_nothing_outside_the_output(command, hostile_log, tmp_path,
                                                                          capsys, monkeypatch) -> None:
    if command == "dataset" and not HAS_DEPTH:
        pytest.skip("replay.depth is not there yet")
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)          # relative names ("../../escape.txt") would land in tmp_path
    out = work / "out"
    args = {"info": ["info", str(hostile_log)], "info-json": ["info", str(hostile_log), "--json"],
            "recover": ["recover", str(hostile_log), "-o", str(out)],
            "export-ros1": ["export", str(hostile_log), "--to", "ros1", "-o", str(out)],
            "export-ros2": ["export", str(hostile_log), "--to", "ros2", "-o", str(out)],
            "slam": ["slam", str(hostile_log), "-o", str(out)],
            "eval": ["eval", str(hostile_log), "-o", str(out)],
            "dataset": ["dataset", str(hostile_log), "-o", str(out)]}[command]
    before = _tree(tmp_path)
    o = run_inproc(replay_main, args, capsys)
    assert o.rc == 0 and "Traceback" not in o.err, o.err
    new = _tree(tmp_path) - before
    assert all(p == out or out in p.parents for p in new), sorted(new)
    assert not Path("/tmp/vslam-escape-absolute.txt").exists()
    if command == "info":
        assert max(len(ln) for ln in o.out.splitlines()) < 400   # huge values are shortened
        assert "con\\x00trol\\n" in o.out and "\x00" not in o.out  # control characters escaped
