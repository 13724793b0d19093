#!/usr/bin/env python3
"""Training loop: Adam (decoupled weight decay) with a one-cycle schedule, validation F1 with
early stopping, best and last checkpoints, resumable, single process or torchrun + DDP.

Interpreter: any python3 with torch >= 1.13 (/usr/bin/python3 with Debian's python3-torch on
the CPU; the GPU machine's python3 with torch 2.x).

  cd examples/pointpillars_drone/train
  python3 -m ppdrone.train --out runs/a --tiny --epochs 1 --max-iters 3 --device cpu
  python3 -m ppdrone.train --out runs/b --twinset ../../../data/twinset --no-intensity --device cuda
  torchrun --nproc_per_node 8 -m ppdrone.train --out runs/c --twinset DIR --device cuda   # 8 GPUs, batch 4 each
  python3 -m ppdrone.train --out runs/d --twinset DIR --no-intensity --device cuda --amp --cudnn-benchmark \
      --init-weights model_last_fp16.safetensors   # go on from exported weights, fresh schedule

Writes into --out (rank 0 only): config.json, log.jsonl (one JSON object per iteration:
losses, lr, the pillarizer's over-limit counts, positives lost at inactive sites),
epochs.jsonl (one per epoch: mean losses, validation P/R/F1 and counts, seconds),
checkpoint_last.pt (after every epoch and every --checkpoint-every iterations),
checkpoint_best.pt and model_best.safetensors (at every better validation F1) and, at the end,
model.safetensors. --resume goes on from checkpoint_last.pt: the data order of an epoch is a
function of (seed, epoch) and every frame a function of (seed, split, epoch, index), so a
resumed run sees the same batches as one that was never interrupted. --init-weights starts a
new run (fresh optimizer, schedule and early stopping) from an exported weights file: how
training goes on across machines that keep only the F16 files (docs/training.md).
"""
from __future__ import annotations

import argparse
import contextlib
import faulthandler
import json
import math
import os
import random
import signal
import sys
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

from .config import Config, default_config, tiny_config
from .data_synthetic import SyntheticDroneDataset, collate
from .export import export_model
from .loss import compute_loss
from .model import PointPillarsDrone
from . import sparse

LOSS_KEYS = ("loss", "cls_loss", "box_loss", "dir_loss")
COUNT_KEYS = ("positives", "positives_active", "positives_lost_inactive", "gt_lost_inactive", "active_sites")
STAT_KEYS = ("points_out_of_range", "points_over_pillar_limit", "pillars_over_limit", "points_in_dropped_pillars",
             "gt_out_of_layers", "drones", "drones_hard", "drones_short", "hard_negative_frames")
EVAL_KEYS = ("tp", "fp", "fn", "hard", "ignored")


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


def to_device(batch: Dict, device, non_blocking: bool = False) -> Dict:
    """The network's inputs and (on a GPU) the targets to the device. From pinned memory
    (the training loader pins on CUDA) non_blocking copies overlap the GPU's work; from
    pageable memory every copy would first wait for the GPU."""
    out = dict(batch)
    for k in ("features", "num_points", "coords"):
        out[k] = batch[k].to(device, non_blocking=non_blocking)
    if torch.device(device).type != "cpu" and batch.get("targets"):
        out["targets"] = [t.to(device, non_blocking=non_blocking) if t is not None else None
                          for t in batch["targets"]]
    return out


def autocast(device, amp: bool):
    """bfloat16 autocast for --amp (no loss scaling needed: bfloat16 has float32's range),
    else nothing. The PFN stays float32 (model.py), batch norm normalises in float32
    (sparse.py), and the head's outputs are cast back to float32 before the loss."""
    if not amp:
        return contextlib.nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)


def float_outputs(out: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
    return {k: (v.float() if torch.is_tensor(v) and v.is_floating_point() else v) for k, v in out.items()}


# ---- starting from exported weights (--init-weights) ---------------------------------------
class TrainSetupError(ValueError):
    """A run that cannot start as asked (weights or checkpoint that do not fit the options);
    the command line prints it without a traceback and exits 2."""


# The config sections that define what the weights mean: the input features and grid, the
# layers, the anchors the head's channels stand for, and the box coding. Training, data, loss
# and post-processing settings may differ between the file's run and this one.
WEIGHT_SECTIONS = ("pillars", "backbone", "anchors", "box_coder")


def load_init_weights(model: PointPillarsDrone, path: str) -> Dict[str, str]:
    """Loads an exported weights file (ppdrone.export, F32 or F16; BN running statistics
    included) into model after checking that its config matches the run's in
    WEIGHT_SECTIONS. Raises TrainSetupError (a ValueError) naming the file and what differs. Returns the file's
    metadata."""
    from . import safetensors_io
    from .config import FORMAT_NAME
    from .export import expected_tensors
    if not os.path.isfile(path):
        raise TrainSetupError(f"--init-weights {path}: no such file")
    try:
        tensors, meta = safetensors_io.load_file(path)
    except ValueError as e:
        raise TrainSetupError(f"--init-weights: {e}") from None
    if meta.get("format") != FORMAT_NAME or "config" not in meta:
        raise TrainSetupError(f"--init-weights {path}: not a ppdrone.export weights file (metadata format "
                              f"{meta.get('format')!r}, expected {FORMAT_NAME!r} with a config)")
    file_cfg = Config.from_json(meta["config"]).to_dict()
    run_cfg = model.cfg.to_dict()
    diff = [f"{sec}.{k}: file {file_cfg[sec].get(k)!r}, this run {v!r}" for sec in WEIGHT_SECTIONS
            for k, v in run_cfg[sec].items() if file_cfg[sec].get(k) != v]
    if diff:
        raise TrainSetupError(f"--init-weights {path}: its config does not match this run's ({'; '.join(diff)}); "
                              f"give the options of the run that wrote it (e.g. --no-intensity, --tiny) or "
                              f"--config with its config")
    expected = expected_tensors(model.cfg)
    extra, missing = sorted(set(tensors) - set(expected)), sorted(set(expected) - set(tensors))
    if extra or missing:
        raise TrainSetupError(f"--init-weights {path}: tensors differ from this config's: missing {missing}, extra {extra}")
    state = model.state_dict()
    for k, shape in expected.items():
        t = tensors[k]
        if tuple(t.shape) != tuple(shape):
            raise TrainSetupError(f"--init-weights {path}: tensor {k!r} has shape {tuple(t.shape)}, expected {tuple(shape)}")
        if t.dtype.kind != "f" or t.dtype.itemsize not in (2, 4):
            raise TrainSetupError(f"--init-weights {path}: tensor {k!r} is {t.dtype}, expected F16 or F32")
        state[k] = torch.from_numpy(t.astype(np.float32)).to(state[k].device)
    model.load_state_dict(state)
    return meta


# ---- distributed context ------------------------------------------------------------------
@dataclass
class Dist:
    """World size, rank and local rank from torchrun's environment (1, 0, 0 without it).
    Started by torchrun (WORLD_SIZE set), even with one process, the run is data-parallel:
    a process group, DDP and the synchronized-BN code path (so 1 rank and N ranks run the
    same arithmetic); a plain `python3 -m ppdrone.train` is not."""
    world: int = 1
    rank: int = 0
    local_rank: int = 0
    initialized_here: bool = False
    launched: bool = False

    @property
    def active(self) -> bool:
        return self.launched

    @property
    def main(self) -> bool:
        return self.rank == 0

    def all_sum(self, values: List[float]) -> List[float]:
        if not self.active:
            return list(values)
        import torch.distributed as dist
        t = torch.tensor(values, dtype=torch.float64, device=self.device)
        dist.all_reduce(t)
        return t.tolist()

    def any(self, flag: bool) -> bool:
        return self.all_sum([1.0 if flag else 0.0])[0] > 0

    def barrier(self) -> None:
        if self.active:
            import torch.distributed as dist
            dist.barrier()


def dist_from_env(device: torch.device) -> Dist:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    d = Dist(world=world, rank=int(os.environ.get("RANK", "0")), local_rank=int(os.environ.get("LOCAL_RANK", "0")),
             launched="WORLD_SIZE" in os.environ)
    d.device = device
    if d.launched:
        import torch.distributed as dist
        if not dist.is_initialized():
            # NCCL between GPUs, gloo between CPU processes; env:// rendezvous (torchrun's variables).
            dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
            d.initialized_here = True
        if dist.get_world_size() != world or dist.get_rank() != d.rank:
            raise RuntimeError("WORLD_SIZE/RANK disagree with the initialised process group")
    return d


def resolve_device(device: str, ctx_local_rank: int) -> torch.device:
    dev = torch.device(device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise RuntimeError(f"--device {device}: this torch ({torch.__version__}) sees no CUDA device")
        if dev.index is None:
            dev = torch.device("cuda", ctx_local_rank)
        torch.cuda.set_device(dev)
    return dev


# ---- data ---------------------------------------------------------------------------------
def make_datasets(cfg: Config, num_frames: Optional[int]):
    """(train, val or None, description). A twinset when cfg.data.twinset is set, else the
    synthetic source (validation on its own seed when data.val_frames > 0)."""
    tc, dc = cfg.train, cfg.data
    if dc.twinset:
        from .twinset import Twinset, TwinsetDataset
        ts = Twinset(dc.twinset)
        n = tc.frames_per_epoch if num_frames is None else num_frames
        train = TwinsetDataset(cfg, ts, "train", num_frames=n)
        split = ts.split(dc.val_fraction, dc.val_scenes, dc.split_by)
        val = TwinsetDataset(cfg, ts, "val", num_frames=dc.val_frames) if split["val"]["backgrounds"].size else None
        info = {"twinset": dc.twinset, "generator": ts.meta_backgrounds.get("generator", ""),
                "train_backgrounds": int(split["train"]["backgrounds"].size),
                "val_backgrounds": int(split["val"]["backgrounds"].size),
                "train_instances": int(split["train"]["instances"].size),
                "val_instances": int(split["val"]["instances"].size), "mode": dc.mode}
        if dc.hard_negatives:
            info["hard_negatives"] = use_hard_negatives(train.frames, ts, dc)
        return train, val, info
    if dc.hard_negatives:
        raise TrainSetupError(f"--hard-negatives {dc.hard_negatives}: hard negatives weight a twinset's backgrounds; "
                              f"give --twinset")
    n = int(num_frames or tc.frames_per_epoch)
    train = SyntheticDroneDataset(cfg, n, seed=tc.seed)
    val = SyntheticDroneDataset(cfg, dc.val_frames, seed=tc.seed + 7919) if dc.val_frames > 0 else None
    return train, val, {"synthetic": True, "frames": n, "val_frames": dc.val_frames}


def use_hard_negatives(frames, ts, dc) -> Dict:
    """--hard-negatives FILE --hard-negative-share P: checks the file against the twinset and
    the run's training backgrounds (ppdrone/hard_negatives.py) and hands its backgrounds with
    detections to the training frames; returns the file's summary for the run's records."""
    from .hard_negatives import HardNegativesError, load_for_training
    try:
        hb, counts, summary = load_for_training(dc.hard_negatives, ts, frames.backgrounds, dc.hard_negative_share)
    except HardNegativesError as e:
        raise TrainSetupError(str(e)) from None
    frames.set_hard_negatives(hb, counts, dc.hard_negative_share)
    return summary


def set_epoch(ds, epoch: int) -> None:
    if hasattr(ds, "set_epoch"):
        ds.set_epoch(epoch)


# ---- steps --------------------------------------------------------------------------------
def train_step(model, cfg, opt, sched, device, batch, amp: bool = False) -> Dict[str, float]:
    b = to_device(batch, device, non_blocking=True)
    lr = opt.param_groups[0]["lr"]  # the rate this step uses
    with autocast(device, amp):
        out = model(b["features"], b["num_points"], b["coords"], b["batch_size"])
    if amp:
        out = float_outputs(out)
    losses = compute_loss(cfg, out, b["targets"], host_counts=False)
    opt.zero_grad()
    losses["loss"].backward()
    params = [p for p in opt.param_groups[0]["params"]]
    grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.train.grad_clip_norm)
    opt.step()
    sched.step()
    # Every value the log needs in one device-to-host transfer (each float() of a CUDA tensor
    # is a wait for the GPU); float32 -> float64 -> Python float is exact, as float() was.
    on_dev = [k for k, v in losses.items() if torch.is_tensor(v)]
    vals = torch.stack([torch.as_tensor(losses[k]).detach().reshape(()).to(torch.float64) for k in on_dev] +
                       [grad_norm.detach().reshape(()).to(device=losses["loss"].device, dtype=torch.float64)]).tolist()
    got = dict(zip(on_dev + ["grad_norm"], vals))
    rec = {k: (got[k] if k in got else v) for k, v in losses.items()}
    for k in ("positives", "positives_active", "positives_lost_inactive", "gt_lost_inactive"):
        rec[k] = int(round(rec[k]))
    rec["grad_norm"] = got["grad_norm"]
    rec["lr"] = lr
    rec["active_sites"] = int(out["sites"].shape[0])
    return rec


class EpochItems(torch.utils.data.Dataset):
    """Items keyed (epoch, index): one DataLoader (one set of worker processes) serves every
    epoch of a run and prefetches across epoch ends and validations. A frame is a function of
    (seed, split, epoch, index) only, so this changes nothing but the speed."""

    def __init__(self, ds):
        self.ds = ds

    def __len__(self):
        return len(self.ds)

    def __getitem__(self, key):
        epoch, index = key
        set_epoch(self.ds, epoch)
        return self.ds[index]


class CachedItems:
    """Validation frames are fixed (twinset validation: the epoch-0 composition; synthetic:
    a function of (seed, index)), so each is made and pillarized once per run."""

    def __init__(self, ds):
        self.ds, self.items = ds, {}

    def __len__(self):
        return len(self.ds)

    def __getitem__(self, i):
        if i not in self.items:
            self.items[i] = self.ds[i]
        return self.items[i]


def at_threshold(cfg: Config, threshold: float) -> Config:
    """cfg, or a copy of it with post.score_threshold lowered to threshold."""
    if threshold >= cfg.post.score_threshold:
        return cfg
    low = Config.from_json(cfg.to_json())
    low.post.score_threshold = threshold
    return low


def add_threshold_counts(counts: Dict[float, Dict[str, int]], dets: torch.Tensor, boxes, gt_points, cfg: Config) -> None:
    """One frame's TP / FP / FN / hard / ignored added to counts[t] for every threshold t of
    counts, from the detections `dets` (rows of nms.postprocess) made at the lowest of them."""
    from .metrics import match_frame
    low = min(counts)
    for t in counts:
        dt = dets[dets[:, 7] >= t] if t > low else dets
        c = match_frame(dt[:, :7], dt[:, 7], boxes, gt_points, cfg.train.eval_iou, cfg.data.min_points)
        for key in EVAL_KEYS:
            counts[t][key] += c[key]


def validate(model: PointPillarsDrone, ds, cfg: Config, device, ctx: Dist, batch_size: int, amp: bool = False,
             thresholds: Sequence[float] = ()) -> Dict:
    """P/R/F1 at 3D IoU >= train.eval_iou over the validation frames (this rank's share:
    frames rank, rank + world, ...; counts summed over ranks). amp: the forward pass under
    bfloat16 autocast (as trained with --amp); post-processing in float32.

    thresholds: also score these score thresholds; the result then has "by_threshold"
    ({"0.15": counts and P/R/F1, ...}) and "best_threshold" (highest F1, the lower threshold on a
    tie). One post-processing pass at the lowest threshold serves all: greedy NMS keeps a box
    whatever lower-scored boxes exist, so its detections with score >= t are those of a pass at
    t (exact while post.max_detections is not reached at the lowest threshold)."""
    from .anchors import make_anchors
    from .metrics import summarize
    from .nms import postprocess
    anchors = make_anchors(cfg, dtype=torch.float32, device=device)
    mine = list(range(ctx.rank, len(ds), ctx.world))
    ts = sorted({float(cfg.post.score_threshold)} | {float(t) for t in thresholds})
    counts = {t: {k: 0 for k in EVAL_KEYS} for t in ts}
    pcfg = at_threshold(cfg, ts[0])
    was_training = model.training
    model.eval()
    with torch.no_grad():
        for k in range(0, len(mine), batch_size):
            batch = collate([ds[i] for i in mine[k:k + batch_size]])
            b = to_device(batch, device)
            with autocast(device, amp):
                out = model(b["features"], b["num_points"], b["coords"], b["batch_size"])
            if amp:
                out = float_outputs(out)
            dets = postprocess(pcfg, out, anchors, b["batch_size"])
            for f, d in enumerate(dets):
                add_threshold_counts(counts, d, batch["boxes"][f], batch["gt_points"][f], cfg)
    model.train(was_training)
    per = {}
    for t in ts:
        total = ctx.all_sum([float(counts[t][k]) for k in EVAL_KEYS] + [float(len(mine))])
        ct = {k: int(v) for k, v in zip(EVAL_KEYS, total[:-1])}
        ct["frames"] = int(total[-1])
        ct.update(summarize(ct))
        per[t] = ct
    result = dict(per[float(cfg.post.score_threshold)])
    if thresholds:
        result["by_threshold"] = {f"{t:g}": per[t] for t in ts}
        result["best_threshold"] = max(ts, key=lambda t: (per[t]["f1"] if per[t]["f1"] is not None else -1.0, -t))
    return result


# ---- checkpoints --------------------------------------------------------------------------
def load_checkpoint(path: str, map_location="cpu") -> Dict:
    """torch.load of our own (trusted) checkpoints. torch >= 2.6 defaults to weights_only=True,
    which refuses the scheduler's state in some versions; 1.13 already accepts the argument."""
    try:
        return torch.load(path, map_location=map_location, weights_only=False)
    except TypeError:  # a torch without weights_only
        return torch.load(path, map_location=map_location)


def _atomic_save(obj, path: str) -> None:
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)  # never leave a half-written checkpoint behind


def save_weights(path: str, model, cfg: Config, epoch: int, iteration: int, val) -> None:
    """The weights alone with their config and validation (checkpoint_best.pt, snapshots):
    what ppdrone.export --checkpoint reads."""
    _atomic_save({"model": model.state_dict(), "config": cfg.to_json(), "epoch": epoch,
                  "iteration": iteration, "val": val}, path)


def save_checkpoint(path: str, model, opt, sched, cfg: Config, epoch: int, step_in_epoch: int, iteration: int,
                    best: Optional[Dict] = None, global_batch: int = 0, extra: Optional[Dict] = None):
    _atomic_save({"model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                  "config": cfg.to_json(), "epoch": epoch, "step_in_epoch": step_in_epoch,
                  "iteration": iteration, "torch_rng": torch.get_rng_state(), "best": dict(best or {}),
                  "global_batch": int(global_batch), **(extra or {})}, path)


def _mean(records: List[Dict], key: str) -> Optional[float]:
    vals = [r[key] for r in records if key in r]
    return sum(vals) / len(vals) if vals else None


def _start_profiler(dev):
    acts = [torch.profiler.ProfilerActivity.CPU]
    if dev.type == "cuda":
        acts.append(torch.profiler.ProfilerActivity.CUDA)
    prof = torch.profiler.profile(activities=acts)
    prof.__enter__()
    return prof


def _finish_profiler(prof, dev, steps: int, path: str, log) -> None:
    """Never stops the training: a profiler that fails only logs why."""
    try:
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        prof.__exit__(None, None, None)
        events = prof.key_averages()
        # torch 2.x names the GPU column device_time_total (older: cuda_time_total).
        keys = ("device_time_total", "cuda_time_total") if dev.type == "cuda" else ()
        key = next((k for k in keys if events and hasattr(events[0], k)), "self_cpu_time_total")
        table = events.table(sort_by=key, row_limit=30)
    except Exception as e:  # noqa: BLE001
        log(f"profiler failed ({type(e).__name__}: {e}); training goes on")
        return
    with open(path, "w", encoding="utf-8") as f:
        f.write(f"torch.profiler over {steps} training steps ({dev}), sorted by {key}\n{table}\n")
    log(f"profile of {steps} steps (sorted by {key}; also in {path}):\n{table}")


def run(cfg: Config, out_dir: str, device: str = "cpu", num_frames: Optional[int] = None,
        resume: bool = False, max_iters: Optional[int] = None, checkpoint_every: int = 0,
        workers: int = 0, log=print, max_minutes: Optional[float] = None, sync_bn: Optional[bool] = None,
        log_every: int = 1, init_weights: Optional[str] = None, amp: bool = False,
        cudnn_benchmark: bool = False, profile_steps: int = 0, snapshot_every: int = 0) -> Dict:
    """Trains; returns {"iterations", "records", "epochs", "best", "stopped", "out"}.

    max_iters stops after that many iterations of this call (smoke runs); max_minutes stops
    before the next step (or validation) would pass the wall-clock budget. Either way the
    position is checkpointed and --resume goes on from it. Under torchrun (WORLD_SIZE > 1)
    every rank runs this; sync_bn (default: on under torchrun) shares the BN statistics.

    init_weights: an exported weights file to start from (fresh optimizer and schedule);
    not together with a resume from a checkpoint. amp: bfloat16 autocast. cudnn_benchmark:
    cuDNN times its (deterministic) algorithms per shape and keeps the fastest.
    profile_steps: N > 0 profiles N steps (after 5 warm-up ones) with torch.profiler and logs
    the busiest operators (written to OUT/profile.txt).
    snapshot_every: N > 0 keeps the weights at every Nth validation (epochs N val_every,
    2 N val_every, ...) and at the last epoch
    as OUT/snapshots/epoch_EEE.pt (model, config, epoch, validation; the format of
    checkpoint_best.pt, so ppdrone.export reads it): the trainer's validation on composed frames
    picked worse epochs than the C++ detector on the validation sequences did (sessions 5 and
    9), so the epochs can be scored afterwards and chosen by those."""
    if snapshot_every < 0:
        raise ValueError(f"snapshot_every must be >= 0, got {snapshot_every}")
    t_start = time.time()
    tc = cfg.train
    dev = resolve_device(device, int(os.environ.get("LOCAL_RANK", "0")))  # before NCCL's init
    ctx = dist_from_env(dev)
    ctx.device = dev if (ctx.active and dev.type == "cuda") else torch.device("cpu")
    if not ctx.main:
        log = lambda s: None  # noqa: E731  rank 0 speaks and writes
    if sync_bn is None:
        sync_bn = ctx.active
    if ctx.main:
        os.makedirs(out_dir, exist_ok=True)
    set_determinism(tc.seed)
    if cudnn_benchmark:
        # Still deterministic algorithms only (cudnn.deterministic stays set), but the choice
        # among them is timed per shape instead of taken from cuDNN's heuristics.
        torch.backends.cudnn.benchmark = True
    if amp and dev.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise RuntimeError(f"--amp: {torch.cuda.get_device_name(dev)} has no bfloat16 support")
    if not resume:
        # A new run into an earlier run's directory would append to its logs and could leave its
        # best checkpoint standing as this run's: refused (every rank checks, none has written yet).
        earlier = [f for f in ("checkpoint_last.pt", "checkpoint_best.pt", "epochs.jsonl", "log.jsonl")
                   if os.path.exists(os.path.join(out_dir, f))]
        if earlier:
            raise TrainSetupError(f"{out_dir} holds an earlier run ({', '.join(earlier)}): give --resume to go on "
                                  f"from it, or a new or empty --out")
    train_ds, val_ds, data_info = make_datasets(cfg, num_frames)
    if val_ds is not None:
        val_ds.with_targets = False
        val_ds = CachedItems(val_ds)
    n = len(train_ds)
    bs, gb = tc.batch_size, tc.batch_size * ctx.world
    # One global batch = world ranks x batch_size frames; under DDP an incomplete last global
    # batch is dropped (every rank must take the same number of equal steps).
    steps_per_epoch = n // gb if ctx.active else (n + bs - 1) // bs
    if steps_per_epoch < 1:
        raise ValueError(f"{n} frames per epoch are fewer than one global batch ({ctx.world} x {bs})")
    model = PointPillarsDrone(cfg).to(dev)  # same seed on every rank: the same initial weights
    opt, sched = make_optimizer(cfg, model, tc.epochs * steps_per_epoch)
    ckpt_path = os.path.join(out_dir, "checkpoint_last.pt")
    best_path = os.path.join(out_dir, "checkpoint_best.pt")
    epoch, start_step, iteration = 0, 0, 0
    best = {"f1": None, "epoch": None, "epochs_since_best": 0, "stopped_early": False}
    if init_weights and resume:
        raise TrainSetupError(f"--init-weights starts a new run from a weights file; --resume goes on from "
                              f"{ckpt_path}: give one of them")
    if init_weights:
        meta = load_init_weights(model, init_weights)
        data_info["init_weights"] = {"file": init_weights, "dtype": meta.get("dtype"), "epoch": meta.get("epoch")}
        log(f"weights from {init_weights} ({meta.get('dtype')}); optimizer and schedule start fresh")
    if resume and os.path.exists(ckpt_path):
        ck = load_checkpoint(ckpt_path, map_location=dev)
        old = Config.from_json(ck["config"]).to_dict()
        if old != cfg.to_dict():
            diff = sorted(f"{s}.{k}" for s in old if isinstance(old[s], dict)
                          for k in old[s] if old[s][k] != cfg.to_dict()[s].get(k))
            raise TrainSetupError(f"{ckpt_path} was written with another config (differs in {diff}); resume with "
                                  f"--config {os.path.join(out_dir, 'config.json')} and no overrides")
        if ck.get("global_batch", gb) not in (0, gb):
            raise TrainSetupError(f"{ckpt_path} was written with a global batch of {ck['global_batch']} frames; this run "
                                  f"has {gb} ({ctx.world} x {bs}): resume with the same number of processes")
        if ck.get("hard_negatives") != data_info.get("hard_negatives"):
            raise TrainSetupError(f"{ckpt_path} was written with hard negatives {ck.get('hard_negatives')}; this run "
                                  f"has {data_info.get('hard_negatives')} (the file changed?)")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        epoch, start_step, iteration = ck["epoch"], ck["step_in_epoch"], ck["iteration"]
        best.update(ck.get("best") or {})
        torch.set_rng_state(ck["torch_rng"].cpu())
        log(f"resumed from {ckpt_path}: epoch {epoch}, step {start_step}, iteration {iteration}")
    if ctx.main:
        cfg.save(os.path.join(out_dir, "config.json"))  # after the resume check: never clobber a run's config
    net = model
    if ctx.active:
        from torch.nn.parallel import DistributedDataParallel as DDP
        # find_unused_parameters: a BN layer whose rank saw no active site in this batch gets
        # no gradient there; DDP must not wait for it.
        net = DDP(model, device_ids=[dev.index] if dev.type == "cuda" else None,
                  broadcast_buffers=not sync_bn, find_unused_parameters=True)
    if sync_bn and ctx.active:
        import torch.distributed as dist
        sparse.set_sync_batch_norm(dist.group.WORLD)
    log(json.dumps({"data": data_info, "frames_per_epoch": n, "steps_per_epoch": steps_per_epoch,
                    "world_size": ctx.world, "batch_per_rank": bs, "sync_bn": bool(sync_bn and ctx.active),
                    "device": str(dev), "torch": torch.__version__, "amp": bool(amp),
                    "cudnn_benchmark": bool(cudnn_benchmark), "workers": workers}))

    records, epoch_records = [], []
    stopped = None
    budget = None if max_minutes is None else 60.0 * max_minutes
    last_step_s, last_val_s = 0.0, 0.0
    log_file = open(os.path.join(out_dir, "log.jsonl"), "a", encoding="utf-8") if ctx.main else None
    epochs_file = open(os.path.join(out_dir, "epochs.jsonl"), "a", encoding="utf-8") if ctx.main else None

    ck_extra = {"hard_negatives": data_info["hard_negatives"]} if "hard_negatives" in data_info else None

    def checkpoint(ep, st):
        if ctx.main:
            save_checkpoint(ckpt_path, model, opt, sched, cfg, ep, st, iteration, best, gb, extra=ck_extra)
        ctx.barrier()

    def out_of_time(need_s: float) -> bool:
        return budget is not None and ctx.any(time.time() - t_start + need_s > budget)

    # The batches of every remaining epoch, as (epoch, frame) keys. Rank r takes frames
    # [r bs, (r + 1) bs) of each global batch: the union over ranks of step k is exactly what
    # one process with batch world x bs sees at step k.
    plan = []
    for e in range(epoch, tc.epochs):
        order = epoch_order(tc.seed, e, n)
        for k in range(start_step if e == epoch else 0, steps_per_epoch):
            idx = order[k * gb + ctx.rank * bs: k * gb + (ctx.rank + 1) * bs] if ctx.active else order[k * bs:(k + 1) * bs]
            plan.append([(e, i) for i in idx])
    # Frames are made and pillarized in worker processes when asked (one set for the whole
    # run); pinned batches on a GPU so that their copies do not wait for it.
    loader = torch.utils.data.DataLoader(EpochItems(train_ds), batch_sampler=plan, collate_fn=collate,
                                         num_workers=workers, pin_memory=dev.type == "cuda") if plan else []
    batch_iter = iter(loader)
    profiler, profile_at = None, 5

    try:
        while epoch < tc.epochs and stopped is None:
            net.train()
            set_epoch(train_ds, epoch)
            epoch_recs = [r for r in records if r["epoch"] == epoch]
            t_epoch = time.time()
            for step in range(start_step, steps_per_epoch):
                if max_iters is not None and len(records) >= max_iters:
                    stopped = "max_iters"
                elif out_of_time(last_step_s):
                    stopped = "max_minutes"
                if stopped:
                    checkpoint(epoch, step)
                    break
                t_wait = time.time()
                batch = next(batch_iter)
                if profile_steps and len(records) == profile_at and ctx.main:
                    profiler = _start_profiler(dev)
                t0 = time.time()
                rec = train_step(net, cfg, opt, sched, dev, batch, amp=amp)
                last_step_s = time.time() - t0
                if profiler is not None and len(records) + 1 == profile_at + profile_steps:
                    _finish_profiler(profiler, dev, profile_steps, os.path.join(out_dir, "profile.txt"), log)
                    profiler = None
                sums = ctx.all_sum([rec[k] for k in LOSS_KEYS] + [float(rec[k]) for k in COUNT_KEYS] +
                                   [float(batch["stats"].get(k, 0)) for k in STAT_KEYS])
                for i, k in enumerate(LOSS_KEYS):
                    rec[k] = sums[i] / ctx.world  # the global batch's loss (ranks have equal batches)
                for i, k in enumerate(COUNT_KEYS + STAT_KEYS):
                    rec[k] = int(round(sums[len(LOSS_KEYS) + i]))
                rec.update({"epoch": epoch, "step": step, "iteration": iteration,
                            "seconds": round(last_step_s, 4), "data_seconds": round(t0 - t_wait, 4)})
                records.append(rec)
                epoch_recs.append(rec)
                if ctx.main and (log_every <= 1 or iteration % log_every == 0):
                    log_file.write(json.dumps(rec) + "\n")
                    log_file.flush()
                    log(f"epoch {epoch} step {step} it {iteration} loss {rec['loss']:.4f} (cls {rec['cls_loss']:.4f} "
                        f"box {rec['box_loss']:.4f} dir {rec['dir_loss']:.4f}) pos {rec['positives_active']}"
                        f"/{rec['positives']} lr {rec['lr']:.2e} {rec['seconds']:.2f}s")
                iteration += 1
                if checkpoint_every and iteration % checkpoint_every == 0:
                    checkpoint(epoch, step + 1)
            if stopped:
                break
            train_s = time.time() - t_epoch
            # Validation (start_step == steps_per_epoch on resume: the epoch's steps are done).
            val = None
            last_epoch = epoch + 1 == tc.epochs
            if val_ds is not None and ((epoch + 1) % tc.val_every == 0 or last_epoch):
                if out_of_time(last_val_s):
                    stopped = "max_minutes"
                    checkpoint(epoch, steps_per_epoch)  # resume validates this epoch first
                    break
                t0 = time.time()
                val = validate(model, val_ds, cfg, dev, ctx, bs, **({"amp": True} if amp else {}),
                               thresholds=tc.tune_thresholds)
                last_val_s = time.time() - t0
                sel = val["by_threshold"][f"{val['best_threshold']:g}"] if tc.tune_thresholds else val
                f1 = sel["f1"] if sel["f1"] is not None else -1.0
                if best["f1"] is None or f1 > best["f1"]:
                    best.update({"f1": f1, "epoch": epoch, "epochs_since_best": 0, "val": val})
                    if ctx.main:
                        best_cfg = cfg
                        if tc.tune_thresholds:  # the best epoch's operating point travels with it
                            best_cfg = Config.from_json(cfg.to_json())
                            best_cfg.post.score_threshold = float(val["best_threshold"])
                        save_weights(best_path, model, best_cfg, epoch, iteration, val)
                        saved_cfg, model.cfg = model.cfg, best_cfg
                        try:
                            export_model(model, os.path.join(out_dir, "model_best.safetensors"),
                                         extra_metadata={"epoch": str(epoch), "val": json.dumps(val)})
                        finally:
                            model.cfg = saved_cfg
                else:
                    best["epochs_since_best"] += 1
                # Every Nth of the validations at epochs val_every, 2 val_every, ... (resume-stable;
                # an epoch validated here is one of those, or the last).
                if ctx.main and snapshot_every and ((epoch + 1) // tc.val_every % snapshot_every == 0 or last_epoch):
                    os.makedirs(os.path.join(out_dir, "snapshots"), exist_ok=True)
                    save_weights(os.path.join(out_dir, "snapshots", f"epoch_{epoch:03d}.pt"), model, cfg, epoch,
                                 iteration, val)
            erec = {"epoch": epoch, "iterations": iteration, "steps": len(epoch_recs),
                    "train_seconds": round(train_s, 3), "val_seconds": round(last_val_s, 3) if val else None,
                    "elapsed_seconds": round(time.time() - t_start, 3), "lr": opt.param_groups[0]["lr"]}
            if dev.type == "cuda":
                erec["max_gpu_memory_gib"] = round(torch.cuda.max_memory_allocated(dev) / 2 ** 30, 3)
            for k in LOSS_KEYS:
                erec[k] = _mean(epoch_recs, k)
            erec["val"] = val
            erec["best_f1"], erec["best_epoch"] = best["f1"], best["epoch"]
            epoch_records.append(erec)
            if ctx.main:
                epochs_file.write(json.dumps(erec) + "\n")
                epochs_file.flush()
                if val:
                    tuned = ""
                    if tc.tune_thresholds:
                        bt = val["best_threshold"]
                        v2 = val["by_threshold"][f"{bt:g}"]
                        tuned = (f"; at threshold {bt:g}: P {v2['precision']} R {v2['recall']} F1 {v2['f1']} "
                                 f"(tp {v2['tp']} fp {v2['fp']} fn {v2['fn']})")
                    log(f"epoch {epoch} val P {val['precision']} R {val['recall']} F1 {val['f1']} "
                        f"(tp {val['tp']} fp {val['fp']} fn {val['fn']} hard {val['hard']}){tuned} best {best['f1']} "
                        f"@ {best['epoch']}")
            epoch, start_step = epoch + 1, 0
            if val is not None and tc.early_stop_patience and best["epochs_since_best"] >= tc.early_stop_patience:
                best["stopped_early"] = True
                stopped = "early_stopping"
            checkpoint(epoch, 0)
        if ctx.main:
            export_model(model, os.path.join(out_dir, "model.safetensors"))
    finally:
        del batch_iter  # stops the loader's worker processes
        if profiler is not None:
            profiler.__exit__(None, None, None)
        if log_file:
            log_file.close()
            epochs_file.close()
        if ctx.active:
            sparse.set_sync_batch_norm(None)
    ctx.barrier()
    if ctx.initialized_here:
        import torch.distributed as dist
        dist.destroy_process_group()
    return {"iterations": iteration, "records": records, "epochs": epoch_records, "out": out_dir,
            "best": {k: best[k] for k in ("f1", "epoch", "stopped_early")}, "stopped": stopped,
            "epoch": epoch, "seconds": round(time.time() - t_start, 3)}


def build_config(args) -> Config:
    cfg = Config.load(args.config) if args.config else (tiny_config() if args.tiny else default_config())
    if args.twinset is not None:
        cfg.data.twinset = args.twinset
        if not args.config:
            # Twinset intensities are the LiDAR's 0..255 (as in LAS); the network sees [0, 1].
            cfg.pillars.intensity_scale = 1.0 / 255.0
            if args.frames is None:
                cfg.train.frames_per_epoch = 0  # one frame per training background
    for arg, section, key in (("epochs", "train", "epochs"), ("batch_size", "train", "batch_size"),
                              ("frames", "train", "frames_per_epoch"), ("lr", "train", "lr"),
                              ("seed", "train", "seed"), ("patience", "train", "early_stop_patience"),
                              ("val_every", "train", "val_every"), ("mode", "data", "mode"),
                              ("val_fraction", "data", "val_fraction"), ("val_frames", "data", "val_frames"),
                              ("split_by", "data", "split_by"), ("layer_balance", "data", "layer_balance"),
                              ("hard_negatives", "data", "hard_negatives"),
                              ("hard_negative_share", "data", "hard_negative_share"),
                              ("tune_thresholds", "train", "tune_thresholds"),
                              ("min_points", "data", "min_points"), ("intensity_scale", "pillars", "intensity_scale")):
        v = getattr(args, arg)
        if v is not None:
            setattr(getattr(cfg, section), key, v)
    if args.no_intensity:
        cfg.pillars.use_intensity = False
    return cfg.validate()


def main(argv: List[str] = None) -> int:
    ap = argparse.ArgumentParser(description="Train the altitude-stratified PointPillars drone detector "
                                             "(run under torchrun for several processes: DDP)")
    ap.add_argument("--config", help="config JSON (default: the default config, or --tiny's)")
    ap.add_argument("--tiny", action="store_true", help="start from the small test config")
    ap.add_argument("--twinset", help="twinset directory (backgrounds.safetensors + instances.safetensors); "
                                      "default: synthetic frames")
    ap.add_argument("--mode", choices=["twin", "euclidean", "scenes"],
                    help="twinset composition (default twin): see docs/training.md")
    ap.add_argument("--no-intensity", action="store_true", help="intensity feature = 0 (pillars.use_intensity false)")
    ap.add_argument("--intensity-scale", type=float, help="pillars.intensity_scale (twinset default 1/255)")
    ap.add_argument("--epochs", type=int)
    ap.add_argument("--batch-size", type=int, help="frames per process (per GPU)")
    ap.add_argument("--frames", type=int, help="frames per epoch (twinset default: one per training background)")
    ap.add_argument("--val-fraction", type=float, help="share of the backgrounds for validation (default 0.2)")
    ap.add_argument("--split-by", choices=["sequence", "scene"],
                    help="validation = the tail of every scene name's backgrounds (sequence, default) or whole scene names")
    ap.add_argument("--val-frames", type=int, help="validation frames (0: one per validation background)")
    ap.add_argument("--layer-balance", type=float, metavar="B",
                    help="share of the drone draws balanced over altitude layers, 0..1 (default 0: uniform "
                         "over instances)")
    ap.add_argument("--hard-negatives", metavar="FILE",
                    help="false positives per training background (python3 -m ppdrone.hard_negatives) for "
                         "--hard-negative-share")
    ap.add_argument("--hard-negative-share", type=float, metavar="P",
                    help="share of training frames, 0..1, whose background is drawn from those with detections in "
                         "--hard-negatives FILE, in proportion to their counts (default 0: off)")
    ap.add_argument("--min-points", type=int, help="drones with fewer returns are hard cases (default 10)")
    ap.add_argument("--patience", type=int, help="early stopping: validated epochs without a better F1 (0: off)")
    ap.add_argument("--val-every", type=int, help="epochs between validations")
    ap.add_argument("--lr", type=float)
    ap.add_argument("--tune-thresholds", type=float, nargs="+", metavar="T",
                    help="also validate at these score thresholds; the best epoch is chosen by the best F1 over "
                         "them and exported with that post.score_threshold (train.tune_thresholds)")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu",
                    help="cpu, cuda (under torchrun: cuda:LOCAL_RANK) or cuda:N")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--resume", action="store_true", help="go on from OUT/checkpoint_last.pt")
    ap.add_argument("--init-weights", metavar="FILE",
                    help="start from an exported weights file (ppdrone.export / train_gpu.sh's F16 or F32 "
                         "safetensors, BN statistics included) with a fresh optimizer and schedule; its config "
                         "must match this run's pillars, backbone, anchors and box_coder")
    ap.add_argument("--amp", action="store_true",
                    help="mixed precision: bfloat16 autocast for the backbone, upsamples and head (PFN, batch-norm "
                         "statistics and losses stay float32)")
    ap.add_argument("--cudnn-benchmark", action="store_true",
                    help="let cuDNN time its deterministic algorithms per shape (GPU speed; CPU: no effect)")
    ap.add_argument("--profile-steps", type=int, default=0, metavar="N",
                    help="profile N training steps after 5 warm-up ones (torch.profiler; OUT/profile.txt)")
    ap.add_argument("--max-iters", type=int, help="stop after this many iterations (smoke runs)")
    ap.add_argument("--max-minutes", type=float, help="stop (checkpointed, resumable) before this wall-clock budget")
    ap.add_argument("--checkpoint-every", type=int, default=0)
    ap.add_argument("--snapshot-every", type=int, default=0, metavar="N",
                    help="keep the weights at every Nth validation and the last epoch as OUT/snapshots/epoch_EEE.pt "
                         "(to choose the epoch afterwards with the C++ detector on the validation sequences)")
    ap.add_argument("--workers", type=int, default=0, help="data-loading worker processes (per rank)")
    ap.add_argument("--threads", type=int, help="torch CPU threads per process (torch.set_num_threads)")
    ap.add_argument("--log-every", type=int, default=1, help="write every Nth iteration to log.jsonl")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--sync-bn", dest="sync_bn", action="store_true", default=None,
                   help="share BN statistics over all ranks (default under torchrun)")
    g.add_argument("--no-sync-bn", dest="sync_bn", action="store_false", help="per-rank BN statistics")
    args = ap.parse_args(argv)
    if hasattr(signal, "SIGUSR1") and argv is None:
        # `kill -USR1` (or ppdrone.launch --timeout) prints every thread's stack and goes on:
        # where a rank waits when a run hangs.
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        cfg = build_config(args)
    except ValueError as e:
        ap.error(str(e))
    if args.snapshot_every < 0:
        ap.error(f"--snapshot-every must be >= 0, got {args.snapshot_every}")
    if args.init_weights and args.resume:
        ap.error("--init-weights starts a new run; --resume goes on from OUT/checkpoint_last.pt: give one of them")
    try:
        result = run(cfg, args.out, device=args.device, resume=args.resume, max_iters=args.max_iters,
                     checkpoint_every=args.checkpoint_every, workers=args.workers, log=lambda s: print(s, flush=True),
                     max_minutes=args.max_minutes, sync_bn=args.sync_bn, log_every=args.log_every,
                     init_weights=args.init_weights, amp=args.amp, cudnn_benchmark=args.cudnn_benchmark,
                     profile_steps=args.profile_steps, snapshot_every=args.snapshot_every)
    except TrainSetupError as e:
        print(f"ppdrone.train: error: {e}", file=sys.stderr, flush=True)
        return 2
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps({"iterations": result["iterations"], "epoch": result["epoch"], "best": result["best"],
                          "stopped": result["stopped"], "seconds": result["seconds"], "out": result["out"]}),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
