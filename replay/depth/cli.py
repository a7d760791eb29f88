"""``vslam-replay dataset``, ``train-depth`` and ``eval-depth``."""

from __future__ import annotations

import argparse
import json
import math

from replay.depth.config import LOSS_NAMES


def _scenes(text: str | None) -> list[str]:
    return [s for s in (text or "").split(",") if s]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the dataset, train-depth and eval-depth subcommands."""
    p = sub.add_parser("dataset", help="write the image–depth pairs of logs into Parquet shards")
    p.add_argument("inputs", nargs="+", metavar="LOG_OR_DIR", help="session logs, or folders of them")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="the dataset folder")
    p.add_argument("--stride", type=int, default=1, metavar="K", help="keep every K-th frame (default 1)")
    p.add_argument("--val-frac", type=float, default=0.1, help="fraction of scenes for val (default 0.1)")
    p.add_argument("--test-frac", type=float, default=0.1, help="fraction of scenes for test (default 0.1)")
    p.add_argument("--val-scenes", metavar="IDS", help="comma-separated scene ids for val (overrides fractions)")
    p.add_argument("--test-scenes", metavar="IDS", help="comma-separated scene ids for test (overrides fractions)")
    p.add_argument("--force", action="store_true", help="overwrite DIR if it exists")
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser("train-depth", help="pretrain the depth network, or fine-tune it with --init")
    p.add_argument("data", metavar="DATA", help="a dataset folder (train split trained, val split evaluated)")
    p.add_argument("-o", "--output", required=True, metavar="CKPT", help="the checkpoint to write")
    p.add_argument("--init", metavar="CKPT", help="fine-tune from this checkpoint")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--loss", default="berhu", choices=LOSS_NAMES)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="CPU threads, pinned (default 1)")
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    p.add_argument("--size", metavar="HxW", help="network input size for pretraining (default 128x160)")
    p.add_argument("--width-mult", type=float, default=1.0, help="MobileNet width multiplier (pretraining)")
    p.add_argument("--no-coords", action="store_true",
                   help="no image-coordinate input channels (pretraining; see docs/depth.md)")
    p.add_argument("--max-pairs", type=int, help="use at most this many pairs per split")
    p.add_argument("--no-flip", action="store_true", help="no random horizontal flips")
    p.add_argument("--force", action="store_true", help="overwrite CKPT if it exists")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval-depth", help="depth metrics of a checkpoint on a dataset split")
    p.add_argument("data", metavar="DATA", help="a dataset folder")
    p.add_argument("checkpoint", metavar="CKPT", help="a train-depth checkpoint")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    p.add_argument("--max-pairs", type=int)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_eval)


def cmd_dataset(args: argparse.Namespace) -> int:
    from replay.depth.dataset import write_dataset

    s = write_dataset(args.inputs, args.output, stride=args.stride, val_frac=args.val_frac,
                      test_frac=args.test_frac, val_scenes=_scenes(args.val_scenes),
                      test_scenes=_scenes(args.test_scenes), force=args.force, progress=True)
    print(f"{args.output}: {s.describe()}")
    return 0


def _size(text: str | None) -> tuple[int, int] | None:
    from replay.depth.errors import DepthError
    if text is None:
        return None
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise DepthError(f"--size {text!r}: expected HxW, e.g. 128x160") from err
    return h, w


def cmd_train(args: argparse.Namespace) -> int:
    from replay.depth.config import ModelConfig, TrainConfig
    from replay.depth.dataset import read_info
    from replay.depth.errors import DepthError
    from replay.depth.train import train_depth

    cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, loss=args.loss, seed=args.seed,
                      threads=args.threads, device=args.device, flip=not args.no_flip)
    model_cfg = None
    size = _size(args.size)
    if args.init is not None:
        if size is not None or args.width_mult != 1.0 or args.no_coords:
            raise DepthError("--size, --width-mult and --no-coords apply to pretraining; fine-tuning keeps the --init network")
    else:
        stats = read_info(args.data)["splits"]["train"].get("stats", {}).get("rgb", {})
        h, w = size or (128, 160)
        model_cfg = ModelConfig(height=h, width=w, width_mult=args.width_mult, coords=not args.no_coords,
                                rgb_mean=stats.get("mean", [0.5] * 3), rgb_std=stats.get("std", [0.25] * 3))
    r = train_depth(args.data, args.output, init=args.init, cfg=cfg, model_cfg=model_cfg, force=args.force,
                    max_pairs=args.max_pairs)
    print(r.describe())
    if r.loss_plot:
        print(f"loss curve: {r.loss_plot}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from replay.depth.train import evaluate_depth

    r = evaluate_depth(args.data, args.checkpoint, split=args.split, batch_size=args.batch_size,
                       device=args.device, threads=args.threads, max_pairs=args.max_pairs, progress=not args.json)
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
