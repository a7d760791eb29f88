"""The paper's monocular protocol, end to end, as one command.

1. Record logs of the ``train`` suite and of ``bench31`` (random walks, tools/depth_logs.py;
   or pass folders of ``vslam-record session`` logs with --train-logs / --bench-logs).
2. Pretrain the depth network on the train suite (val: 10 % of its scenes).
3. Fine-tune it on the 25 bench31 scenes that are not held out.
4. Evaluate depth (pretrained and fine-tuned) on the 6 held-out scenes.
5. With --explore: closed-loop sessions on the held-out scenes, monocular (the fine-tuned
   network) against RGB-D, and their relative coverage at the session's end.

Every step is skipped when its output exists, so a stopped run resumes; results go to
OUT/results.json (the same inputs give the same file), wall-clock times to OUT/timings.json,
and a table is printed.

Usage:
    python tools/depth_protocol.py -o out/depth [--frames 400] [--stride 2] [--pre-epochs 12]
        [--fine-epochs 35] [--width-mult 0.5] [--threads 2] [--explore --duration 240] [--json]

The defaults are the run docs/depth.md reports (about 45 CPU minutes of training on
2 threads here).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchkit import Stopwatch, add_json_flag, finish
from replay.depth import ModelConfig, TrainConfig, evaluate_depth, read_info, train_depth, write_dataset
from replay.depth.config import LOSS_NAMES

HELDOUT = ("bench31/03", "bench31/08", "bench31/13", "bench31/18", "bench31/23", "bench31/28")


def _logs(scene_ids: list[str], folder: Path, frames: int, seed: int) -> list[Path]:
    from depth_logs import record_walk
    from tqdm import tqdm

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for sid in tqdm(scene_ids, unit="log", desc=f"walks → {folder.name}"):
        p = folder / f"{sid.replace('/', '_')}_walk{seed}.mcap"
        if not p.exists():
            record_walk(sid, p, frames, seed)
        out.append(p)
    return out


def _select(logs: list[Path], scenes: set[str], keep: bool) -> list[Path]:
    from replay.depth.pairs import describe_log
    return [p for p in logs if (describe_log(p).scene in scenes) == keep]


def _explore(scenes: list[str], ckpt: Path, out: Path, duration: float, variant: str) -> dict:
    from recorder.config import make_config
    from recorder.session import Session
    from replay.depth import load_depth_source

    src = load_depth_source(ckpt)
    rows = {}
    for sid in scenes:
        row = {}
        for mode in ("rgbd", "mono"):
            log = out / f"{sid.replace('/', '_')}_{mode}.mcap"
            if log.exists():  # resume: the session's result is in its log
                from replay.log import LogReader
                with LogReader(log) as r:
                    row[mode] = float(r.metadata()["result"]["coverage_rel"])
                continue
            cfg = make_config(variant, [f"recorder.duration={duration!r}", f"recorder.mode={mode}"])
            log.parent.mkdir(parents=True, exist_ok=True)
            res = Session(sid, cfg, seed=0, depth_source=src if mode == "mono" else None).run(log, progress=True)
            row[mode] = res.coverage_rel
        rows[sid] = row
    mean = {m: sum(r[m] for r in rows.values()) / len(rows) for m in ("rgbd", "mono")}
    return {"duration_s": duration, "variant": variant, "scenes": rows, "mean": mean,
            "ratio": mean["mono"] / mean["rgbd"] if mean["rgbd"] else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="pretrain → fine-tune → evaluate the depth network (paper protocol)")
    ap.add_argument("-o", "--output", required=True, help="working folder (logs, datasets, checkpoints)")
    ap.add_argument("--train-logs", help="folder of train-suite logs (default: record walks)")
    ap.add_argument("--bench-logs", help="folder of bench31 logs (default: record walks)")
    ap.add_argument("--train-scenes", type=int, default=24, help="use the first N train-suite scenes")
    ap.add_argument("--heldout", default=",".join(HELDOUT), help="comma-separated held-out bench31 scenes")
    ap.add_argument("--frames", type=int, default=400, help="frames per walk log")
    ap.add_argument("--stride", type=int, default=2, help="dataset stride")
    ap.add_argument("--pre-epochs", type=int, default=12)
    ap.add_argument("--fine-epochs", type=int, default=35)
    ap.add_argument("--pre-lr", type=float, default=1e-3)
    ap.add_argument("--fine-lr", type=float, default=5e-4)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--width-mult", type=float, default=0.5)
    ap.add_argument("--size", default="128x160", metavar="HxW")
    ap.add_argument("--loss", default="berhu", choices=LOSS_NAMES)
    ap.add_argument("--threads", type=int, default=2, help="CPU threads, pinned (weights depend on the count)")
    ap.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    ap.add_argument("--explore", action="store_true", help="also run mono vs RGB-D sessions on the held-out scenes")
    ap.add_argument("--duration", type=float, default=240.0, help="session length for --explore (s)")
    ap.add_argument("--variant", default="orient", help="exploration variant for --explore")
    add_json_flag(ap, help="also print the results as one JSON object, the last line of the output")
    args = ap.parse_args(argv)
    from recorder.sim.suites import load_suite

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    heldout = [s for s in args.heldout.split(",") if s]
    # wall-clock measurements go to timings.json, kept apart so that results.json holds only
    # values the same inputs reproduce; a resumed run keeps the times of the steps it skipped
    tpath = out / "timings.json"
    timings = json.loads(tpath.read_text()) if tpath.exists() else {}
    sw = Stopwatch()
    if args.train_logs:
        train_logs = sorted(Path(args.train_logs).rglob("*.mcap"))
    else:
        train_logs = _logs([r.id for r in load_suite("train")][: args.train_scenes], out / "logs" / "train",
                           args.frames, 0)
    if args.bench_logs:
        bench_logs = sorted(Path(args.bench_logs).rglob("*.mcap"))
    else:
        bench_logs = _logs([r.id for r in load_suite("bench31")], out / "logs" / "bench31", args.frames, 0)
    if not (args.train_logs and args.bench_logs):
        timings["logs_s"] = round(sw.seconds, 2)

    sw = Stopwatch()
    ds = {"pretrain": out / "data_pretrain", "finetune": out / "data_finetune", "heldout": out / "data_heldout"}
    built = not all(p.exists() for p in ds.values())
    if not ds["pretrain"].exists():
        write_dataset(train_logs, ds["pretrain"], stride=args.stride, val_frac=0.1, test_frac=0, progress=True)
    if not ds["finetune"].exists():
        write_dataset(_select(bench_logs, set(heldout), keep=False), ds["finetune"], stride=args.stride,
                      val_frac=0, test_frac=0, progress=True)
    if not ds["heldout"].exists():
        write_dataset(_select(bench_logs, set(heldout), keep=True), ds["heldout"], stride=args.stride,
                      val_frac=0, test_frac=1, progress=True)
    if built:
        timings["datasets_s"] = round(sw.seconds, 2)

    h, w = (int(v) for v in args.size.lower().split("x"))
    pre, fine = out / "pretrained.pt", out / "finetuned.pt"
    results: dict = {"datasets": {k: {s: {"pairs": v["pairs"], "scenes": len(v["scenes"])}
                                      for s, v in read_info(p)["splits"].items() if v["pairs"]}
                                  for k, p in ds.items()}}
    info = read_info(ds["pretrain"])
    if not pre.exists():
        stats = info["splits"]["train"]["stats"]["rgb"]
        r = train_depth(ds["pretrain"], pre, model_cfg=ModelConfig(height=h, width=w, width_mult=args.width_mult,
                                                                   rgb_mean=stats["mean"], rgb_std=stats["std"]),
                        cfg=TrainConfig(epochs=args.pre_epochs, batch_size=args.batch_size, lr=args.pre_lr,
                                        loss=args.loss, threads=args.threads, device=args.device))
        print(r.describe())
        timings["pretrained_train_min"] = round(r.seconds / 60, 2)
    if not fine.exists():
        r = train_depth(ds["finetune"], fine, init=pre,
                        cfg=TrainConfig(epochs=args.fine_epochs, batch_size=args.batch_size, lr=args.fine_lr,
                                        loss=args.loss, threads=args.threads, device=args.device))
        print(r.describe())
        timings["finetuned_train_min"] = round(r.seconds / 60, 2)
    from replay.depth import load_checkpoint
    for name, ck in (("pretrained", pre), ("finetuned", fine)):
        c = load_checkpoint(ck)[1]
        results[name] = {"samples": c["train"]["samples"],
                         "epochs": c["train"]["epochs"], "device": c["train"]["device"],
                         "heldout": evaluate_depth(ds["heldout"], ck, device=args.device,
                                                   threads=args.threads)["metrics"]}
    if args.explore:
        results["explore"] = _explore(heldout, fine, out / "sessions", args.duration, args.variant)
    (out / "results.json").write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    tpath.write_text(json.dumps(timings, indent=1, sort_keys=True) + "\n")

    print(f"\nheld-out scenes: {', '.join(heldout)}")
    print(f"{'network':<12} {'AbsRel':>7} {'SqRel':>7} {'RMSE':>7} {'RMSElog':>8} {'δ1':>6} {'δ2':>6} {'δ3':>6}  train")
    for name in ("pretrained", "finetuned"):
        m, r = results[name]["heldout"], results[name]
        print(f"{name:<12} {m['abs_rel']:>7.3f} {m['sq_rel']:>7.3f} {m['rmse']:>7.3f} {m['rmse_log']:>8.3f} "
              f"{m['delta1']:>6.3f} {m['delta2']:>6.3f} {m['delta3']:>6.3f}  "
              f"{r['samples']} samples, {timings.get(name + '_train_min', '?')} min on {r['device']}")
    if "explore" in results:
        e = results["explore"]
        print(f"coverage at {e['duration_s']:g} s: mono {e['mean']['mono']:.1%} vs RGB-D {e['mean']['rgbd']:.1%} "
              f"(ratio {e['ratio']:.2f}; goal >= 0.85)")
    return finish(results, args.json, sort_keys=True)


if __name__ == "__main__":
    sys.exit(main())
