"""Bad input to dataset / train-depth / eval-depth / --depth-model: one error line, exit 2, nothing lost."""

from __future__ import annotations

import argparse
import json
import os
import zipfile

import pytest
import torch

from depth_samples import walk_log, one_thread  # noqa: F401  (autouse fixture)
from replay.cli import build_parser, main
from replay.depth import (DepthError, ModelConfig, TrainConfig, evaluate_depth, load_checkpoint,
                          load_depth_source, train_depth, write_dataset)

TINY = ModelConfig(height=64, width=64, width_mult=0.25)
SCENES = ["bench31/03", "bench31/04", "bench31/05"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("badlogs")
    return [walk_log(d / f"w{i}.mcap", s, frames=4, seed=i) for i, s in enumerate(SCENES)]


@pytest.fixture(scope="module")
def data(logs):
    out = logs[0].parent / "ds"
    write_dataset(logs, out, val_scenes=[SCENES[1]], test_scenes=[SCENES[2]])
    return out


@pytest.fixture(scope="module")
def ckpt(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("badckpt") / "net.pt"
    train_depth(data, out, cfg=TrainConfig(epochs=1, batch_size=4), model_cfg=TINY, progress=False, plot=False)
    return out


def one_error_line(capsys, prog: str = "vslam-replay") -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.startswith(f"{prog}: error: ") and err.count("\n") == 1, err
    return err


# -- 1. --max-pairs < 1 ---------------------------------------------------------------------------

@pytest.mark.parametrize("n", ["0", "-2"])
def test_max_pairs_below_one_is_refused_by_train_and_eval(data, ckpt, tmp_path, capsys, n):
    out = tmp_path / "x.pt"
    assert main(["train-depth", str(data), "-o", str(out), "--max-pairs", n, "--epochs", "1"]) == 2
    assert "--max-pairs must be at least 1" in one_error_line(capsys)
    assert not out.exists()
    assert main(["eval-depth", str(data), str(ckpt), "--max-pairs", n]) == 2
    assert "--max-pairs must be at least 1" in one_error_line(capsys)
    with pytest.raises(DepthError, match="max_pairs must be at least 1"):
        train_depth(data, out, cfg=TrainConfig(epochs=1), model_cfg=TINY, max_pairs=int(n), progress=False)
    with pytest.raises(DepthError, match="max_pairs must be at least 1"):
        evaluate_depth(data, ckpt, max_pairs=int(n))


def test_max_pairs_of_one_still_trains_and_evaluates(data, ckpt, tmp_path, capsys):
    out = tmp_path / "one.pt"
    assert main(["train-depth", str(data), "-o", str(out), "--max-pairs", "1", "--epochs", "1",
                 "--size", "64x64", "--width-mult", "0.25"]) == 0
    assert main(["eval-depth", str(data), str(out), "--max-pairs", "1", "--json"]) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert r["pairs"] == 1 and r["metrics"]["pixels"] > 0


def test_eval_refuses_a_bad_batch_size_or_thread_count(data, ckpt, capsys):
    for flag in ("--batch-size", "--threads"):
        assert main(["eval-depth", str(data), str(ckpt), flag, "0"]) == 2
        assert f"{flag} must be at least 1" in one_error_line(capsys)


# -- 2. an evaluation without pairs or valid pixels is an error, not NaN ---------------------------

def test_eval_without_a_valid_ground_truth_pixel_is_an_error_not_nan(data, ckpt, tmp_path, capsys):
    ck = torch.load(ckpt, weights_only=True)
    ck["model"]["min_depth"], ck["model"]["max_depth"] = 50.0, 60.0  # the walk logs see < 10 m
    far = tmp_path / "far.pt"
    torch.save(ck, far)
    assert main(["eval-depth", str(data), str(far), "--json"]) == 2
    err = one_error_line(capsys)
    assert "test split" in err and "no metric can be computed" in err and "[50, 60] m" in err
    with pytest.raises(DepthError, match="no metric"):
        evaluate_depth(data, far, split="val")


def test_training_refuses_a_val_split_without_valid_pixels_before_training(data, tmp_path):
    out = tmp_path / "far.pt"
    with pytest.raises(DepthError, match="val split.*no metric"):
        train_depth(data, out, cfg=TrainConfig(epochs=1, batch_size=4), progress=False, plot=False,
                    model_cfg=ModelConfig(height=64, width=64, width_mult=0.25, min_depth=50.0, max_depth=60.0))
    assert not out.exists()


# -- 3. files that are not checkpoints ------------------------------------------------------------

def _bad_files(d, ckpt):
    good = torch.load(ckpt, weights_only=True)
    files = {}

    def put(name, content):
        p = d / name
        p.write_bytes(content) if isinstance(content, bytes) else torch.save(content, p)
        files[name] = p

    put("notes.txt", b"hello, this is a text file\nnot a network\n")
    put("empty.pt", b"")
    put("random.pt", bytes(range(256)) * 8 + os.urandom(512))
    z = d / "photos.zip"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("photos/readme.md", "not a checkpoint")
    files["photos.zip"] = z
    z = d / "garbage.pt"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("archive/data.pkl", b"hello garbage")
    files["garbage.pt"] = z
    put("truncated.pt", ckpt.read_bytes()[:2000])
    put("weights.pt", {"state_dict": good["state_dict"], "epoch": 3})
    put("tensor.pt", torch.zeros(3))
    put("nokeys.pt", {"format": "vslam-depth-checkpoint", "version": 1})
    put("v2.pt", {**good, "version": 2})
    put("badmodel.pt", {**good, "model": "fastdepth"})
    put("badweights.pt", {**good, "state_dict": {"w": [1, 2]}})
    put("baddata.pt", {**good, "data": "ds"})
    put("badmean.pt", {**good, "model": {**good["model"], "rgb_mean": ["a", "b", "c"]}})
    (d / "folder.pt").mkdir()
    files["folder.pt"] = d / "folder.pt"
    files["missing.pt"] = d / "missing.pt"
    return files


EXPECTED = {
    "notes.txt": "not a torch checkpoint: a text file", "empty.pt": "the file is empty",
    "random.pt": "not a torch checkpoint: a binary file", "photos.zip": "zip archive without the data.pkl",
    "garbage.pt": "not a torch checkpoint: it does not load", "truncated.pt": "damaged zip archive",
    "weights.pt": "not a depth-network checkpoint (no 'vslam-depth-checkpoint' format tag; "
                  "the torch file holds the keys epoch, state_dict)",
    "tensor.pt": "the torch file holds a Tensor", "nokeys.pt": "missing the key(s) 'model', 'state_dict'",
    "v2.pt": "checkpoint format v2 is not v1", "badmodel.pt": "'model' is a str, not a dict",
    "badweights.pt": "'state_dict' entry 'w' is not a named tensor", "baddata.pt": "'data' is a str, not a dict",
    "badmean.pt": "rgb_mean", "folder.pt": "a folder, not a checkpoint file", "missing.pt": "no such checkpoint",
}


@pytest.fixture(scope="module")
def bad_files(ckpt, tmp_path_factory):
    return _bad_files(tmp_path_factory.mktemp("notckpt"), ckpt)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_a_file_that_is_not_a_checkpoint_gives_one_line_naming_it(name, bad_files, data, tmp_path, capsys):
    bad = bad_files[name]
    with pytest.raises(DepthError, match="^" + str(bad).replace(".", r"\.") + ": ") as e:
        load_checkpoint(bad)
    assert EXPECTED[name] in str(e.value)
    with pytest.raises(DepthError):
        load_depth_source(bad, device="cpu")
    assert main(["eval-depth", str(data), str(bad)]) == 2
    err = one_error_line(capsys)
    assert str(bad) in err and EXPECTED[name] in err
    out = tmp_path / "fine.pt"
    assert main(["train-depth", str(data), "--init", str(bad), "-o", str(out), "--epochs", "1"]) == 2
    assert str(bad) in one_error_line(capsys)
    assert not out.exists()


def test_record_mono_with_a_text_file_as_depth_model_is_one_line_and_writes_no_log(bad_files, tmp_path, capsys):
    from recorder.cli import main as record
    out = tmp_path / "mono.mcap"
    assert record(["session", "--scene", "bench31/03", "--mode", "mono", "--depth-model",
                   str(bad_files["notes.txt"]), "-o", str(out), "-q"]) == 2
    err = one_error_line(capsys, "vslam-record")
    assert "notes.txt: not a torch checkpoint: a text file" in err
    assert not out.exists()


def test_a_good_checkpoint_still_loads_through_every_entry_point(ckpt, data):
    model, ck = load_checkpoint(ckpt)
    assert ck["format"] == "vslam-depth-checkpoint" and model.cfg.width == 64
    assert load_depth_source(ckpt, device="cpu").cfg == model.cfg
    assert evaluate_depth(data, ckpt)["metrics"]["pixels"] > 0


# -- 4. dataset: an empty train split is refused before anything is written ------------------------

@pytest.mark.parametrize("how, named", [
    (["--val-scenes", SCENES[0]], "--val-scenes bench31/03 holds out every scene (val: bench31/03)"),
    (["--test-scenes", SCENES[0], "--val-frac", "0"], "--test-scenes bench31/03 holds out every scene"),
    (["--val-frac", "0", "--test-frac", "1"], "--val-frac 0 --test-frac 1 holds out every scene (test: bench31/03)"),
])
def test_dataset_refuses_a_split_that_leaves_train_empty_single_log(logs, tmp_path, capsys, how, named):
    out = tmp_path / "ds"
    assert main(["dataset", str(logs[0]), "-o", str(out), *how]) == 2
    err = one_error_line(capsys)
    assert "the train split would be empty" in err and named in err and "--eval-only" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_dataset_refuses_every_scene_held_out_and_keeps_the_existing_output(logs, tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["dataset", *map(str, logs), "-o", str(out)]) == 0
    before = (out / "info.json").read_bytes()
    capsys.readouterr()
    assert main(["dataset", *map(str, logs), "-o", str(out), "--force", "--val-scenes", ",".join(SCENES[:2]),
                 "--test-scenes", SCENES[2]]) == 2
    err = one_error_line(capsys)
    assert "val: bench31/03, bench31/04; test: bench31/05" in err
    assert "--val-scenes bench31/03,bench31/04 --test-scenes bench31/05" in err
    assert (out / "info.json").read_bytes() == before
    assert main(["dataset", *map(str, logs[:2]), "-o", str(out), "--force", "--val-frac", "0.5",
                 "--test-frac", "0.5"]) == 2
    assert "lower --val-frac/--test-frac to sum below 1" in one_error_line(capsys)
    assert (out / "info.json").read_bytes() == before


def test_dataset_of_one_log_trains_by_default_and_eval_only_allows_a_held_out_dataset(logs, tmp_path):
    assert main(["dataset", str(logs[0]), "-o", str(tmp_path / "one")]) == 0
    info = json.loads((tmp_path / "one" / "info.json").read_text())
    assert info["splits"]["train"]["scenes"] == [SCENES[0]] and info["splits"]["train"]["pairs"] == 4
    assert main(["dataset", *map(str, logs[:2]), "-o", str(tmp_path / "held"), "--val-frac", "0",
                 "--test-frac", "1", "--eval-only"]) == 0
    info = json.loads((tmp_path / "held" / "info.json").read_text())
    assert info["splits"]["train"]["pairs"] == 0 and info["splits"]["test"]["scenes"] == SCENES[:2]


# -- --help: every option explained, with its default ---------------------------------------------

@pytest.mark.parametrize("command", ["dataset", "train-depth", "eval-depth"])
def test_every_option_of_the_depth_commands_has_help_and_shows_its_default(command):
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parser = sub.choices[command]
    text = " ".join(parser.format_help().split())
    fmt = parser._get_formatter()
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{command} {action.dest}: no help text"
        if action.option_strings and not action.required:
            shown = fmt._get_help_string(action)
            assert "(default" in shown, f"{command} {action.option_strings[0]}: no default in its help"
            assert " ".join((shown % {**vars(action), "default": action.default}).split()) in text


# -- 5. dataset warns of a log with a damaged footer, as info, slam, eval and export do ------------

def test_dataset_of_a_log_with_a_cut_footer_warns_once_and_still_builds(recorded_log, tmp_path, capsys):
    # the footer record (29 bytes) and the closing magic (8): every chunk intact, no summary
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recorded_log.read_bytes()[:-37])
    warning = f"vslam-replay: warning: {cut}: no summary (unfinished recording?); reading by linear scan"
    assert main(["info", str(cut)]) == 0
    assert capsys.readouterr().err.splitlines() == [warning]
    out = tmp_path / "ds"
    assert main(["dataset", str(cut), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.splitlines().count(warning) == 1 and "error" not in err, err
    info = json.loads((out / "info.json").read_text())
    assert info["pairs"] == 80 and info["splits"]["train"]["pairs"] == 80
