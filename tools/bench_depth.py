"""Benchmark the depth network: does the loader keep up with training, and how fast is inference?

Interleaved in one run (the machine's speed drifts), each repeat times
  end-to-end: batches from PairDataset (shuffle, flips) → train step, and
  model-only: the same number of train steps on one batch already in memory;
``loader_ratio`` = end-to-end samples/s ÷ model-only samples/s (goal >= 0.9).
``infer_fps``: the monocular depth source (resize, predict, resize back) on a
160×120 camera frame at batch 1, default network size.

Usage:
    python tools/bench_depth.py [--steps 20] [--repeats 3] [--batch-size 16] [--width-mult 1.0]
                                [--threads 1] [--json]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from benchkit import Stopwatch, add_json_flag, finish, timed
from depth_logs import record_walk
from replay.depth import ModelConfig, PairDataset, build_model, write_dataset
from replay.depth.infer import DepthSource
from replay.depth.train import train_step


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="depth network benchmark")
    ap.add_argument("--steps", type=int, default=20, help="train steps per timing")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--width-mult", type=float, default=1.0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frames", type=int, default=48, help="frames per log (3 logs)")
    add_json_flag(ap)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    cl = device.type == "cpu"
    with tempfile.TemporaryDirectory(prefix="bench-depth-") as tmp:
        tmp = Path(tmp)
        logs = [record_walk(s, tmp / f"w{i}.mcap", args.frames, i)
                for i, s in enumerate(["bench31/03", "bench31/10", "train/02"])]
        s, t_ds = timed(write_dataset, logs, tmp / "ds", val_frac=0, test_frac=0)
        cfg = ModelConfig(width_mult=args.width_mult)
        ds, t_load = timed(PairDataset, tmp / "ds", "train", (cfg.height, cfg.width))
    torch.manual_seed(0)
    model = build_model(cfg).to(device)
    if cl:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    fixed = tuple(t.to(device) for t in ds.batch(np.arange(args.batch_size)))
    gen = torch.Generator().manual_seed(0)

    def end_to_end() -> float:
        n = 0
        with Stopwatch() as sw:
            while n < args.steps * args.batch_size:
                for rgb, depth in ds.batches(args.batch_size, shuffle=True, generator=gen, flip=True,
                                             drop_last=True):
                    train_step(model, opt, rgb.to(device), depth.to(device), channels_last=cl)
                    n += rgb.shape[0]
                    if n >= args.steps * args.batch_size:
                        break
            _sync(device)
        return n / sw.seconds

    def model_only() -> float:
        with Stopwatch() as sw:
            for _ in range(args.steps):
                train_step(model, opt, *fixed, channels_last=cl)
            _sync(device)
        return args.steps * args.batch_size / sw.seconds

    model.train()
    train_step(model, opt, *fixed, channels_last=cl)  # warm-up
    e2e, mo = [], []
    for _ in range(args.repeats):
        e2e.append(end_to_end())
        mo.append(model_only())
    ratio = float(np.median(np.array(e2e) / np.array(mo)))

    src = DepthSource(build_model(cfg), device)
    frame = np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    src(frame)
    n_inf = 30
    with Stopwatch() as sw:
        for _ in range(n_inf):
            src(frame)
    infer_fps = n_inf / sw.seconds
    net = src.model
    x = torch.from_numpy(np.ascontiguousarray(frame[:128].transpose(2, 0, 1)))[None].to(device)
    x = torch.nn.functional.interpolate(x.float(), (cfg.height, cfg.width)).to(torch.uint8)
    with Stopwatch() as sw:
        for _ in range(n_inf):
            net.predict(x.contiguous(memory_format=torch.channels_last) if cl else x)
        _sync(device)
    net_fps = n_inf / sw.seconds

    res = {"loader_ratio": round(ratio, 3), "train_samples_per_s": round(float(np.median(e2e)), 2),
           "model_only_samples_per_s": round(float(np.median(mo)), 2), "infer_fps": round(infer_fps, 2),
           "net_only_fps": round(net_fps, 2), "dataset_pairs": s.pairs, "dataset_write_s": round(t_ds, 2),
           "dataset_load_s": round(t_load, 2), "batch_size": args.batch_size, "width_mult": args.width_mult,
           "input": f"{cfg.height}x{cfg.width}", "threads": args.threads, "device": device.type}
    print(f"depth network {res['input']} width {args.width_mult} on {device.type}, {args.threads} thread(s), "
          f"batch {args.batch_size}, {args.repeats}×{args.steps} steps interleaved")
    print(f"  {'dataset':<28} {s.pairs} pairs written in {t_ds:.2f} s, loaded in {t_load:.2f} s")
    print(f"  {'train end-to-end':<28} {res['train_samples_per_s']:>8.1f} samples/s")
    print(f"  {'train model-only':<28} {res['model_only_samples_per_s']:>8.1f} samples/s")
    print(f"  {'loader ratio (goal >= 0.9)':<28} {ratio:>8.3f}")
    print(f"  {'inference, depth source':<28} {infer_fps:>8.1f} fps (160x120 in, batch 1)")
    print(f"  {'inference, network only':<28} {net_fps:>8.1f} fps")
    return finish(res, args.json, sort_keys=True)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


if __name__ == "__main__":
    sys.exit(main())
