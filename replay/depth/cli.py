"""``vslam-replay dataset``, ``train-depth`` and ``eval-depth``."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from replay.depth.config import LOSS_NAMES, ModelConfig, TrainConfig
from replay.errors import HelpFormatter as _HelpFormatter


def _scenes(text: str | None) -> list[str]:
    return [s for s in (text or "").split(",") if s]


def _max_pairs(value: int | None) -> None:
    from replay.depth.train import check_max_pairs
    check_max_pairs(value, "--max-pairs")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the dataset, train-depth and eval-depth subcommands."""
    fmt: dict[str, Any] = {"formatter_class": _HelpFormatter}
    p = sub.add_parser("dataset", help="write the image–depth pairs of logs into Parquet shards", **fmt)
    p.add_argument("inputs", nargs="+", metavar="LOG_OR_DIR", help="session logs, or folders of them")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="the dataset folder")
    p.add_argument("--stride", type=int, default=1, metavar="K", help="keep every K-th frame")
    p.add_argument("--val-frac", type=float, default=0.1, metavar="F",
                   help="fraction of the scenes for val (rounded; below val + test = 1 train keeps a scene)")
    p.add_argument("--test-frac", type=float, default=0.1, metavar="F",
                   help="fraction of the scenes for test (rounded; below val + test = 1 train keeps a scene)")
    p.add_argument("--val-scenes", metavar="IDS",
                   help="comma-separated scene ids for val; naming scenes (here or in --test-scenes) "
                        "replaces both fractions (default: none, use the fractions)")
    p.add_argument("--test-scenes", metavar="IDS",
                   help="comma-separated scene ids for test; naming scenes (here or in --val-scenes) "
                        "replaces both fractions (default: none, use the fractions)")
    p.add_argument("--eval-only", action="store_true",
                   help="allow every scene in val/test (an empty train split): a dataset of held-out "
                        "scenes for eval-depth only")
    p.add_argument("--force", action="store_true", help="replace DIR if an earlier dataset command wrote it")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="also print the summary as one JSON object (last line)")
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser("train-depth", help="pretrain the depth network, or fine-tune it with --init", **fmt)
    p.add_argument("data", metavar="DATA", help="a dataset folder (train split trained, val split evaluated)")
    p.add_argument("-o", "--output", required=True, metavar="CKPT", help="the checkpoint to write")
    p.add_argument("--init", metavar="CKPT", help="fine-tune from this checkpoint (default: none, pretrain)")
    # the training flags are shorthands for --set depth.KEY=VALUE; their defaults are TrainConfig's
    train = TrainConfig()
    p.add_argument("--epochs", type=int, metavar="N", help=f"passes over the train split (default: {train.epochs})")
    p.add_argument("--batch-size", type=int, metavar="B", help=f"pairs per step (default: {train.batch_size})")
    p.add_argument("--lr", type=float,
                   help=f"peak learning rate, cosine schedule down to lr/10 (default: {train.lr:g})")
    p.add_argument("--loss", choices=LOSS_NAMES, help=f"training loss, see docs/depth.md (default: {train.loss})")
    p.add_argument("--seed", type=int, metavar="S",
                   help=f"seed of the weights, shuffling and flips (default: {train.seed})")
    p.add_argument("--threads", type=int, metavar="T", help=f"CPU threads, pinned (default: {train.threads})")
    p.add_argument("--set", action="append", default=[], metavar="depth.KEY=VALUE",
                   help="a training parameter (depth.weight_decay=0, depth.channels_last=false; docs/depth.md "
                        "lists them); the flags above are shorthands and win over --set")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"),
                   help=f"where to train, auto: CUDA when present (default: {train.device})")
    model = ModelConfig()
    p.add_argument("--size", metavar="HxW",
                   help=f"network input size for pretraining (default: {model.height}x{model.width})")
    p.add_argument("--width-mult", type=float, metavar="M",
                   help=f"MobileNet width multiplier (pretraining; default: {model.width_mult:g})")
    p.add_argument("--no-coords", action="store_true",
                   help="no image-coordinate input channels (pretraining; see docs/depth.md)")
    p.add_argument("--max-pairs", type=int, metavar="N",
                   help="use at most N pairs per split, N >= 1 (default: all)")
    p.add_argument("--no-flip", action="store_true", help="no random horizontal flips")
    p.add_argument("--force", action="store_true", help="replace CKPT if it is a checkpoint")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="also print the result as one JSON object (last line)")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval-depth", help="depth metrics of a checkpoint on a dataset split", **fmt)
    p.add_argument("data", metavar="DATA", help="a dataset folder")
    p.add_argument("checkpoint", metavar="CKPT", help="a train-depth checkpoint")
    p.add_argument("--split", default="test", choices=("train", "val", "test"), help="the split to evaluate")
    p.add_argument("--batch-size", type=int, default=16, metavar="B", help="images per network call")
    p.add_argument("--threads", type=int, default=1, metavar="T", help="CPU threads, pinned")
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"),
                   help="where to run the network (auto: CUDA when present)")
    p.add_argument("--max-pairs", type=int, metavar="N",
                   help="evaluate at most N pairs of the split, N >= 1 (default: all)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_eval)


def cmd_dataset(args: argparse.Namespace) -> int:
    from replay.depth.dataset import write_dataset

    s = write_dataset(args.inputs, args.output, stride=args.stride, val_frac=args.val_frac,
                      test_frac=args.test_frac, val_scenes=_scenes(args.val_scenes),
                      test_scenes=_scenes(args.test_scenes), force=args.force, progress=not args.quiet,
                      require_train=not args.eval_only)
    print(f"{args.output}: {s.describe()}")
    if args.json:
        print(json.dumps(_jsonable(s), sort_keys=True))
    return 0


def _jsonable(obj) -> dict:
    """A result dataclass as a JSON object (paths as strings)."""
    import dataclasses
    from pathlib import Path

    def conv(v):
        if isinstance(v, Path):
            return str(v)
        if isinstance(v, dict):
            return {str(k): conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v
    return conv(dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) and not isinstance(obj, type)
                else dict(obj))


def _size(text: str | None) -> tuple[int, int] | None:
    from replay.depth.errors import DepthError
    if text is None:
        return None
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise DepthError(f"--size {text!r}: expected HxW, e.g. 128x160") from err
    return h, w


def train_config(args: argparse.Namespace):
    """TrainConfig from ``--set depth.KEY=VALUE`` and the shorthand flags (which win).

    Raises:
        ConfigError: an unknown key or a bad value, naming it.
    """
    from replay.config import ConfigError, apply_overrides

    items = []
    for item in args.set:
        key = item.split("=", 1)[0].strip()
        if not key.startswith("depth."):
            raise ConfigError(f"train-depth --set {key!r}: training parameters are depth.KEY (depth.lr=0.0005)")
        items.append(item[len("depth."):].lstrip())
    flags = {"epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr, "loss": args.loss,
             "seed": args.seed, "threads": args.threads, "device": args.device}
    items += [f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in flags.items() if v is not None]
    if args.no_flip:
        items.append("flip=false")
    try:
        return apply_overrides(TrainConfig(), items)
    except ConfigError as err:
        raise ConfigError(f"train-depth: a training parameter (depth.*): {err}") from err


def cmd_train(args: argparse.Namespace) -> int:
    from replay.depth.dataset import read_info
    from replay.depth.errors import DepthError
    from replay.depth.train import train_depth

    _max_pairs(args.max_pairs)
    cfg = train_config(args)
    model_cfg = None
    size = _size(args.size)
    if args.init is not None:
        if size is not None or args.width_mult is not None or args.no_coords:
            raise DepthError("--size, --width-mult and --no-coords apply to pretraining; fine-tuning keeps the "
                             "--init network")
    else:
        stats = read_info(args.data)["splits"]["train"].get("stats", {}).get("rgb", {})
        # what is not given is ModelConfig's default
        given: dict = {"coords": not args.no_coords}
        if size is not None:
            given["height"], given["width"] = size
        if args.width_mult is not None:
            given["width_mult"] = args.width_mult
        for key, name in (("mean", "rgb_mean"), ("std", "rgb_std")):
            if key in stats:
                given[name] = stats[key]
        model_cfg = ModelConfig(**given)
    r = train_depth(args.data, args.output, init=args.init, cfg=cfg, model_cfg=model_cfg, force=args.force,
                    max_pairs=args.max_pairs, progress=not args.quiet)
    print(r.describe())
    if r.loss_plot:
        print(f"loss curve: {r.loss_plot}")
    if args.json:
        # the wall-clock training time stays on the human line: a result holds no clock
        print(json.dumps({k: v for k, v in _jsonable(r).items() if k != "seconds"}, sort_keys=True))
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from replay.depth.errors import DepthError
    from replay.depth.train import evaluate_depth

    _max_pairs(args.max_pairs)
    for flag, v in (("--batch-size", args.batch_size), ("--threads", args.threads)):
        if v < 1:
            raise DepthError(f"{flag} must be at least 1, got {v}")
    r = evaluate_depth(args.data, args.checkpoint, split=args.split, batch_size=args.batch_size,
                       device=args.device, threads=args.threads, max_pairs=args.max_pairs,
                       progress=not (args.json or args.quiet))
    if args.json:
        print(json.dumps(r, sort_keys=True, default=lambda v: None if isinstance(v, float) and math.isnan(v) else v))
        return 0
    m = r["metrics"]
    print(f"{r['checkpoint']} on {r['data']} [{r['split']}: {r['pairs']} pairs, {len(r['scenes'])} scenes]")
    print(f"  AbsRel {m['abs_rel']:.4f}  SqRel {m['sq_rel']:.4f}  RMSE {m['rmse']:.4f} m  "
          f"RMSElog {m['rmse_log']:.4f}")
    print(f"  δ<1.25 {m['delta1']:.4f}  δ<1.25² {m['delta2']:.4f}  δ<1.25³ {m['delta3']:.4f}  "
          f"({m['pixels']} valid pixels)")
    return 0
