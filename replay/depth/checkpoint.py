"""Checkpoints: weights plus the model config, the data trained on, and the metrics reached.

A checkpoint holds plain values only (tensors, dicts, lists, strings, numbers),
so it loads with ``torch.load(..., weights_only=True)``: a file that needs
unpickling arbitrary objects is refused, never executed.
"""

from __future__ import annotations

import os
import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any, Sequence

import torch

from replay.depth.config import ModelConfig
from replay.depth.errors import DepthError
from replay.depth.model import FastDepth, build_model

FORMAT = "vslam-depth-checkpoint"
FORMAT_VERSION = 1


def save_checkpoint(path: str | os.PathLike[str], model: FastDepth, *, data: dict[str, Any],
                    train: dict[str, Any], metrics: dict[str, Any], history: dict[str, Any],
                    init: dict[str, Any] | None = None, force: bool = False,
                    inputs: Sequence[str | os.PathLike[str]] = ()) -> Path:
    """Write a checkpoint atomically (temp file, then rename).

    Args:
        data: provenance of the training data (path, fingerprint, scenes, pairs).
        train: the TrainConfig as a dict.
        metrics: validation metrics at the end of training.
        history: loss per step and per epoch.
        init: the provenance of the checkpoint fine-tuned from (None for pretraining).
        inputs: what the run read (the dataset, the init checkpoint): never overwritten.

    Raises:
        LogError: the file exists without ``force``, or is not a checkpoint, or is an input.
    """
    from replay.log.output import atomic_output

    state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    ckpt = {"format": FORMAT, "version": FORMAT_VERSION, "model": model.cfg.to_dict(), "state_dict": state,
            "data": data, "train": train, "metrics": metrics, "history": history, "init": init,
            "versions": _versions(torch)}
    with atomic_output(path, force, kind="checkpoint", inputs=inputs) as tmp:
        torch.save(ckpt, tmp)
    return Path(path)


# what torch.save writes: a zip archive (its format since torch 1.6, the one train-depth writes) …
_ZIP_MAGIC = b"PK\x03\x04"
# … or, with _use_new_zipfile_serialization=False, a pickle stream that opens with torch's magic number
_LEGACY_MAGICS = tuple(pickle.dumps(0x1950A86A20F9469CFC6C, protocol=p) for p in range(2, 6))
# the keys a checkpoint needs to give a network; the others are provenance, optional
REQUIRED = ("model", "state_dict")
OPTIONAL = ("data", "train", "metrics", "history", "init", "versions")


def _versions(torch) -> dict[str, str]:
    """What trained a checkpoint: the package version, torch's, and the git revision."""
    from replay import __version__
    from replay.log.metadata import REVISION, code_revision
    out = {"vslam-explore": __version__, "torch": str(torch.__version__)}
    rev = code_revision()
    if rev:
        out[REVISION] = rev
    return out


def _kind_of(head: bytes) -> str:
    """What a file that is not a torch file looks like, for the message (from its first bytes)."""
    if b"\0" not in head:
        try:
            head.decode("utf-8")
            return "a text file"
        except UnicodeDecodeError as err:
            if err.start >= len(head) - 3:  # a multi-byte character cut at the end of the sample
                return "a text file"
    return "a binary file of another format"


def _check_torch_file(p: Path) -> None:
    """Refuse, before torch reads it, a file that is not one torch.save wrote.

    torch's unpickler would otherwise read any bytes as pickle opcodes, and text or
    random bytes fail there with a KeyError or IndexError of its internals.
    """
    try:
        with open(p, "rb") as f:
            head = f.read(4096)
    except OSError as err:
        raise DepthError(f"{p}: cannot read the checkpoint: {err.strerror or err}") from err
    if not head:
        raise DepthError(f"{p}: not a torch checkpoint: the file is empty")
    if head.startswith(_LEGACY_MAGICS):
        return
    if not head.startswith(_ZIP_MAGIC):
        raise DepthError(f"{p}: not a torch checkpoint: {_kind_of(head)}, not a file that torch.save "
                         f"wrote (train-depth writes them)")
    try:
        with zipfile.ZipFile(p) as z:
            names = z.namelist()
    except (zipfile.BadZipFile, OSError, ValueError) as err:
        raise DepthError(f"{p}: not a torch checkpoint: a damaged zip archive ({err})") from err
    if any(n.endswith("/constants.pkl") for n in names):
        raise DepthError(f"{p}: not a checkpoint: a TorchScript archive (torch.jit.save), not the weights "
                         f"and config that train-depth writes")
    if not any(n.endswith("/data.pkl") for n in names):
        shown = ", ".join(names[:3]) + (", …" if len(names) > 3 else "")
        raise DepthError(f"{p}: not a torch checkpoint: a zip archive without the data.pkl that torch.save "
                         f"writes (it holds {shown or 'nothing'})")


def _first_line(err: BaseException) -> str:
    """The error in one line; of torch's weights-only refusals only the unpickler's own words
    (not its advice to load with weights_only=False, which would run the file's code)."""
    text = str(err).strip()
    m = re.search(r"WeightsUnpickler error:\s*(.+)", text, re.S)
    if m:
        text = m.group(1).strip()
    elif text.startswith("Weights only load failed"):
        text = "torch's weights-only unpickler refused it"
    line = text.splitlines()[0].strip() if text else ""
    return f"{type(err).__name__}: {line}" if line else type(err).__name__


def _type_name(v: Any) -> str:
    return "None" if v is None else type(v).__name__


def check_contents(p: str | os.PathLike[str], ckpt: Any) -> dict[str, Any]:
    """``ckpt`` (what torch.load gave for ``p``) if it has this package's checkpoint layout.

    Raises:
        DepthError: not a dict with the format tag, another format version, a missing
            or mistyped key, weights that are not named tensors.
    """
    if not isinstance(ckpt, dict):
        raise DepthError(f"{p}: not a depth-network checkpoint: the torch file holds a {_type_name(ckpt)}, "
                         f"not the dict that train-depth writes")
    if ckpt.get("format") != FORMAT:
        keys = sorted(str(k) for k in ckpt)
        shown = ", ".join(keys[:6]) + (", …" if len(keys) > 6 else "")
        raise DepthError(f"{p}: not a depth-network checkpoint (no {FORMAT!r} format tag; "
                         f"the torch file holds {'the keys ' + shown if keys else 'an empty dict'})")
    version = ckpt.get("version")
    if type(version) is not int or version != FORMAT_VERSION:
        raise DepthError(f"{p}: checkpoint format v{version} is not v{FORMAT_VERSION}, the version this "
                         f"vslam-explore reads")
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise DepthError(f"{p}: incomplete depth-network checkpoint: missing the key(s) "
                         f"{', '.join(map(repr, missing))}")
    for k in REQUIRED:
        if not isinstance(ckpt[k], dict):
            raise DepthError(f"{p}: malformed depth-network checkpoint: {k!r} is a {_type_name(ckpt[k])}, "
                             f"not a dict")
    for k in OPTIONAL:
        if not isinstance(ckpt.get(k), (dict, type(None))):
            raise DepthError(f"{p}: malformed depth-network checkpoint: {k!r} is a {_type_name(ckpt[k])}, "
                             f"not a dict")
    if not all(isinstance(k, str) for k in ckpt["model"]):
        raise DepthError(f"{p}: malformed depth-network checkpoint: the 'model' config has keys that are "
                         f"not names")
    bad = [k for k, v in ckpt["state_dict"].items() if not (isinstance(k, str) and isinstance(v, torch.Tensor))]
    if bad:
        raise DepthError(f"{p}: malformed depth-network checkpoint: 'state_dict' entry {bad[0]!r} is not a "
                         f"named tensor")
    return ckpt


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The checkpoint's contents (weights on the CPU), checked for format and layout.

    The one place a checkpoint file is validated: the commands (``eval-depth``,
    ``train-depth --init``, ``vslam-record --depth-model``) all read it through here.

    Raises:
        DepthError: missing, not a file torch.save wrote, holds pickled objects,
            another format or version, a missing or mistyped key.
    """
    p = Path(path)
    if not p.exists():
        raise DepthError(f"{p}: no such checkpoint")
    if p.is_dir():
        raise DepthError(f"{p}: a folder, not a checkpoint file")
    if not p.is_file():
        raise DepthError(f"{p}: not a regular file, so not a checkpoint")
    _check_torch_file(p)
    try:
        with warnings.catch_warnings():
            # torch's note on a legacy (non-zip) file's pickle protocol: the refusal below says it all
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if "Unsupported global" not in str(err):
            raise DepthError(f"{p}: not a torch checkpoint: it does not unpickle ({_first_line(err)})") from err
        raise DepthError(f"{p}: refused: the file holds pickled objects beyond tensors and plain values "
                         f"(torch.load weights_only=True); only load checkpoints written by train-depth") from err
    except Exception as err:
        raise DepthError(f"{p}: not a torch checkpoint: it does not load ({_first_line(err)})") from err
    return check_contents(p, ckpt)


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[FastDepth, dict[str, Any]]:
    """The network (on the CPU, in eval mode) and the checkpoint's contents.

    Raises:
        DepthError: as :func:`read_checkpoint`, or a checkpoint of another architecture.
    """
    ckpt = read_checkpoint(path)
    try:
        cfg = ModelConfig.from_dict(dict(ckpt["model"]))
    except DepthError as err:
        raise DepthError(f"{path}: {err}") from err
    model = build_model(cfg)
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except (RuntimeError, KeyError, TypeError, ValueError) as err:
        raise DepthError(f"{path}: the weights do not fit a {cfg.arch} network of this config "
                         f"(another architecture?): {str(err).splitlines()[0]}") from err
    model.eval()
    return model, ckpt


def provenance(path: str | os.PathLike[str], ckpt: dict[str, Any]) -> dict[str, Any]:
    """What a fine-tuned checkpoint records of its parent: path, data, metrics, its own parent."""
    return {"path": str(path), "data": ckpt.get("data"), "metrics": ckpt.get("metrics"), "init": ckpt.get("init")}
