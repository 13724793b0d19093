#!/usr/bin/env python3
"""Training loop: Adam (decoupled weight decay) with a one-cycle schedule, resumable.

Interpreter: any python3 with torch >= 1.13 (/usr/bin/python3 with Debian's python3-torch on
the CPU; the GPU machine's python3 with torch 2.11).

  cd examples/pointpillars_drone/train
  python3 -m ppdrone.train --out runs/a --tiny --epochs 1 --max-iters 3 --device cpu
  python3 -m ppdrone.train --out runs/b --epochs 128 --batch-size 4 --device cuda

Writes into --out: config.json, log.jsonl (one JSON object per iteration: losses, lr, the
pillarizer's over-limit counts, positives lost at inactive sites), checkpoint_last.pt (after
every epoch and every --checkpoint-every iterations) and, at the end, model.safetensors.
Run again with --resume to go on from checkpoint_last.pt: the data order of an epoch is a
function of (seed, epoch) and frame i of the synthetic source a function of (seed, i), so a
resumed run sees the same batches as one that was never interrupted.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys
import time
from typing import Dict, List, Optional

import numpy as np
import torch

from .config import Config, default_config, tiny_config
from .data_synthetic import SyntheticDroneDataset, collate
from .export import export_model
from .loss import compute_loss
from .model import PointPillarsDrone


def set_determinism(seed: int) -> None:
    # cuBLAS needs this before its first use to be deterministic.
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)
    torch.backends.cudnn.deterministic = True
    torch.backends.cudnn.benchmark = False
    try:
        torch.use_deterministic_algorithms(True, warn_only=True)
    except TypeError:  # very old torch without warn_only
        pass


def make_optimizer(cfg: Config, model: torch.nn.Module, total_steps: int):
    tc = cfg.train
    # AdamW is Adam with the weight decay decoupled from the gradient (as OpenPCDet's
    # adam_onecycle); one-cycle also cycles beta1 between max_momentum and base_momentum.
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr / tc.div_factor, betas=(tc.max_momentum, 0.99),
                            weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=tc.lr, total_steps=max(1, total_steps), pct_start=tc.pct_start, anneal_strategy="cos",
        cycle_momentum=True, base_momentum=tc.base_momentum, max_momentum=tc.max_momentum,
        div_factor=tc.div_factor, final_div_factor=tc.final_div_factor)
    return opt, sched


def epoch_order(seed: int, epoch: int, n: int) -> List[int]:
    g = torch.Generator().manual_seed(int(seed) * 100003 + int(epoch))
    return torch.randperm(n, generator=g).tolist()


def to_device(batch: Dict, device) -> Dict:
    out = dict(batch)
    for k in ("features", "num_points", "coords"):
        out[k] = batch[k].to(device)
    return out


def train_step(model, batch, cfg, opt, sched, device) -> Dict[str, float]:
    b = to_device(batch, device)
    lr = opt.param_groups[0]["lr"]  # the rate this step uses
    out = model(b["features"], b["num_points"], b["coords"], b["batch_size"])
    losses = compute_loss(cfg, out, b["targets"])
    opt.zero_grad()
    losses["loss"].backward()
    grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip_norm)
    opt.step()
    sched.step()
    rec = {k: (float(v) if torch.is_tensor(v) else v) for k, v in losses.items()}
    rec["grad_norm"] = float(grad_norm)
    rec["lr"] = lr
    rec["active_sites"] = int(out["sites"].shape[0])
    return rec


def load_checkpoint(path: str, map_location="cpu") -> Dict:
    """torch.load of our own (trusted) checkpoints. torch >= 2.6 defaults to weights_only=True,
    which refuses the scheduler's state in some versions; 1.13 already accepts the argument."""
    try:
        return torch.load(path, map_location=map_location, weights_only=False)
    except TypeError:  # a torch without weights_only
        return torch.load(path, map_location=map_location)


def save_checkpoint(path: str, model, opt, sched, cfg: Config, epoch: int, step_in_epoch: int, iteration: int):
    tmp = path + ".tmp"
    torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                "config": cfg.to_json(), "epoch": epoch, "step_in_epoch": step_in_epoch,
                "iteration": iteration, "torch_rng": torch.get_rng_state()}, tmp)
    os.replace(tmp, path)  # never leave a half-written checkpoint behind


def run(cfg: Config, out_dir: str, device: str = "cpu", num_frames: Optional[int] = None,
        resume: bool = False, max_iters: Optional[int] = None, checkpoint_every: int = 0,
        workers: int = 0, log=print) -> Dict:
    """Trains; returns {"iterations", "records", "out"}. max_iters stops early (a tiny run)."""
    tc = cfg.train
    os.makedirs(out_dir, exist_ok=True)
    set_determinism(tc.seed)
    device = torch.device(device)
    n = int(num_frames or tc.frames_per_epoch)
    dataset = SyntheticDroneDataset(cfg, n, seed=tc.seed)
    steps_per_epoch = max(1, (n + tc.batch_size - 1) // tc.batch_size)
    model = PointPillarsDrone(cfg).to(device)
    opt, sched = make_optimizer(cfg, model, tc.epochs * steps_per_epoch)
    ckpt_path = os.path.join(out_dir, "checkpoint_last.pt")
    epoch, start_step, iteration = 0, 0, 0
    if resume and os.path.exists(ckpt_path):
        ck = load_checkpoint(ckpt_path, map_location=device)
        old = Config.from_json(ck["config"]).to_dict()
        if old != cfg.to_dict():
            diff = sorted(f"{s}.{k}" for s in old if isinstance(old[s], dict)
                          for k in old[s] if old[s][k] != cfg.to_dict()[s].get(k))
            raise ValueError(f"{ckpt_path} was written with another config (differs in {diff}); resume with "
                             f"--config {os.path.join(out_dir, 'config.json')} and no overrides")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        epoch, start_step, iteration = ck["epoch"], ck["step_in_epoch"], ck["iteration"]
        torch.set_rng_state(ck["torch_rng"].cpu())
        log(f"resumed from {ckpt_path}: epoch {epoch}, step {start_step}, iteration {iteration}")
    cfg.save(os.path.join(out_dir, "config.json"))  # after the resume check: never clobber a run's config
    records = []
    log_path = os.path.join(out_dir, "log.jsonl")
    with open(log_path, "a", encoding="utf-8") as log_file:
        while epoch < tc.epochs:
            model.train()
            order = epoch_order(tc.seed, epoch, n)
            batches = [order[k * tc.batch_size:(k + 1) * tc.batch_size] for k in range(start_step, steps_per_epoch)]
            # Frames are made and pillarized in worker processes when asked; frame i depends
            # only on (seed, i), so workers change nothing but the speed.
            loader = torch.utils.data.DataLoader(dataset, batch_sampler=batches, collate_fn=collate,
                                                 num_workers=workers)
            for step, batch in zip(range(start_step, steps_per_epoch), loader):
                if max_iters is not None and len(records) >= max_iters:
                    save_checkpoint(ckpt_path, model, opt, sched, cfg, epoch, step, iteration)
                    export_model(model, os.path.join(out_dir, "model.safetensors"))
                    return {"iterations": iteration, "records": records, "out": out_dir}
                t0 = time.time()
                rec = train_step(model, batch, cfg, opt, sched, device)
                rec.update({"epoch": epoch, "step": step, "iteration": iteration,
                            "seconds": round(time.time() - t0, 4)})
                rec.update({k: batch["stats"][k] for k in ("points_out_of_range", "points_over_pillar_limit",
                                                           "pillars_over_limit", "points_in_dropped_pillars",
                                                           "gt_out_of_layers")})
                records.append(rec)
                log_file.write(json.dumps(rec) + "\n")
                log_file.flush()
                log(f"epoch {epoch} step {step} it {iteration} loss {rec['loss']:.4f} (cls {rec['cls_loss']:.4f} "
                    f"box {rec['box_loss']:.4f} dir {rec['dir_loss']:.4f}) pos {rec['positives_active']}"
                    f"/{rec['positives']} lr {rec['lr']:.2e} {rec['seconds']:.2f}s")
                iteration += 1
                if checkpoint_every and iteration % checkpoint_every == 0:
                    save_checkpoint(ckpt_path, model, opt, sched, cfg, epoch, step + 1, iteration)
            epoch, start_step = epoch + 1, 0
            save_checkpoint(ckpt_path, model, opt, sched, cfg, epoch, 0, iteration)
    export_model(model, os.path.join(out_dir, "model.safetensors"))
    return {"iterations": iteration, "records": records, "out": out_dir}


def main(argv: List[str] = None) -> int:
    ap = argparse.ArgumentParser(description="Train the altitude-stratified PointPillars drone detector")
    ap.add_argument("--config", help="config JSON (default: the default config, or --tiny's)")
    ap.add_argument("--tiny", action="store_true", help="start from the small test config")
    ap.add_argument("--epochs", type=int)
    ap.add_argument("--batch-size", type=int)
    ap.add_argument("--frames", type=int, help="synthetic frames per epoch")
    ap.add_argument("--lr", type=float)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--resume", action="store_true", help="go on from OUT/checkpoint_last.pt")
    ap.add_argument("--max-iters", type=int, help="stop after this many iterations (smoke runs)")
    ap.add_argument("--checkpoint-every", type=int, default=0)
    ap.add_argument("--workers", type=int, default=0, help="data-loading worker processes")
    args = ap.parse_args(argv)
    cfg = Config.load(args.config) if args.config else (tiny_config() if args.tiny else default_config())
    if args.epochs is not None:
        cfg.train.epochs = args.epochs
    if args.batch_size is not None:
        cfg.train.batch_size = args.batch_size
    if args.frames is not None:
        cfg.train.frames_per_epoch = args.frames
    if args.lr is not None:
        cfg.train.lr = args.lr
    if args.seed is not None:
        cfg.train.seed = args.seed
    cfg.validate()
    result = run(cfg, args.out, device=args.device, resume=args.resume, max_iters=args.max_iters,
                 checkpoint_every=args.checkpoint_every, workers=args.workers, log=lambda s: print(s, flush=True))
    print(json.dumps({"iterations": result["iterations"], "out": result["out"]}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
