"""The digital twin's compact training set ("twinset"): reader, frame composer, Dataset.

Interpreter: any python3 with numpy (torch for TwinsetDataset).

A twinset directory holds backgrounds.safetensors (one range and intensity per ray of a
100 ms frame, per background frame, plus the ray directions of each pattern phase) and
instances.safetensors (for each simulated drone instance, only the rays that hit it). The
contract is docs/twin.md ("Twinset format"); docs/training.md repeats it. Frames are composed
on the fly:

  twin       choose a background b and 0..4 instances traced with b's pattern phase whose
             label boxes do not overlap (among those with >= instance_min_returns returns and,
             where the twin gives sensor_height_m, above b's ground); for every ray keep the nearest non-zero range among
             the background and the instances (one ray, one return: the occlusion is exact,
             since the same ray index of the same phase is the same physical ray); each label
             keeps `points` = how many of its returns survived. Re-composed every epoch.
  euclidean  the same background and label boxes as twin, but each drone's points are the
             cluster of an instance from a small pool, rotated about its centre and moved to
             the label's place (the paper's Euclidean augmentation of extracted clusters):
             every background point stays, no occlusion, no scan pattern at the new place.
  scenes     the twin composition of epoch 0, every epoch: a fixed set of whole-scene frames
             (what training on recorded sequences alone gives).

Drones with fewer than min_points surviving returns are hard cases: the matcher ignores the
anchors around them (targets.py) and the evaluation neither counts nor charges them.

Determinism: frame i of split s in epoch e depends only on (seed, s, e, i) (e = 0 always in
the scenes mode and for validation), never on the order in which frames are made.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np

from . import safetensors_io

FORMAT = "twinset-1"
SPLIT_CODES = {"train": 1, "val": 2, "all": 3}


class TwinsetError(ValueError):
    """A twinset file that breaks the contract (the message names the file and tensor)."""


@dataclass
class ComposedFrame:
    points: np.ndarray  # (N, 4) float32 x, y, z, intensity (0..255, the U8 value), ray order
    boxes: np.ndarray  # (G, 7) float32 label boxes
    num_points: np.ndarray  # (G,) int64 surviving returns of each drone
    instance: np.ndarray  # (G,) int64 instance index of each label (the target's, in euclidean mode)
    source: np.ndarray  # (G,) int64 instance whose points were used (== instance except euclidean)
    point_owner: np.ndarray  # (N,) int64 label index of each point, -1 background
    background: int = -1
    phase: int = -1
    drones_requested: int = 0  # how many the plan asked for (fewer when no non-overlapping ones were left)
    hard_negative: bool = False  # the background was a hard-negative draw (TwinsetFrames.set_hard_negatives)

    @property
    def track_ids(self) -> np.ndarray:
        return self.instance


_BG_TENSORS = {"dirs": ("F32", 3), "range_cm": ("U16", 2), "intensity": ("U8", 2), "phase": ("I32", 1)}
_INST_TENSORS = {"offsets": ("I64", 1), "ray": ("I32", 1), "range_m": ("F32", 1), "intensity": ("U8", 1),
                 "phase": ("I32", 1), "box": ("F32", 2), "tight": ("F32", 2)}
_NP = {"F32": np.float32, "U16": np.uint16, "U8": np.uint8, "I32": np.int32, "I64": np.int64}


def _check(path: str, tensors: Dict[str, np.ndarray], spec) -> None:
    for name, (dt, ndim) in spec.items():
        if name not in tensors:
            raise TwinsetError(f"{path}: tensor {name!r} is missing")
        a = tensors[name]
        if a.dtype != np.dtype(_NP[dt]) or a.ndim != ndim:
            raise TwinsetError(f"{path}: tensor {name!r} is {a.dtype} with {a.ndim} dims, expected {dt} with {ndim}")
    extra = sorted(set(tensors) - set(spec))
    if extra:
        raise TwinsetError(f"{path}: unexpected tensors {extra}")


class Twinset:
    """Both files, validated against the contract; arrays kept as read (numpy)."""

    def __init__(self, directory: str):
        self.directory = directory
        bp = os.path.join(directory, "backgrounds.safetensors")
        ip = os.path.join(directory, "instances.safetensors")
        for p in (bp, ip):
            if not os.path.isfile(p):
                raise TwinsetError(f"{p}: not found (a twinset directory holds backgrounds.safetensors "
                                   f"and instances.safetensors)")
        bg, bmeta = safetensors_io.load_file(bp)
        inst, imeta = safetensors_io.load_file(ip)
        _check(bp, bg, _BG_TENSORS)
        _check(ip, inst, _INST_TENSORS)
        for p, meta in ((bp, bmeta), (ip, imeta)):
            if meta.get("format") != FORMAT:
                raise TwinsetError(f"{p}: metadata format is {meta.get('format')!r}, expected {FORMAT!r}")
        self.dirs = bg["dirs"]
        k, r, three = self.dirs.shape
        if three != 3 or k < 1 or r < 1:
            raise TwinsetError(f"{bp}: dirs has shape {self.dirs.shape}, expected [K >= 1, R >= 1, 3]")
        norms = np.linalg.norm(self.dirs.astype(np.float64), axis=-1)
        if not np.all(np.abs(norms - 1.0) < 1e-3):
            bad = np.argwhere(~(np.abs(norms - 1.0) < 1e-3))[0]
            raise TwinsetError(f"{bp}: dirs[{bad[0]}, {bad[1]}] is not a unit vector (norm {norms[tuple(bad)]})")
        self.range_cm, self.bg_intensity, self.bg_phase = bg["range_cm"], bg["intensity"], bg["phase"]
        b = self.range_cm.shape[0]
        if self.range_cm.shape != (b, r) or self.bg_intensity.shape != (b, r) or self.bg_phase.shape != (b,):
            raise TwinsetError(f"{bp}: range_cm {self.range_cm.shape}, intensity {self.bg_intensity.shape}, "
                               f"phase {self.bg_phase.shape} must be [B, {r}], [B, {r}], [B]")
        if b < 1:
            raise TwinsetError(f"{bp}: no backgrounds")
        if np.any((self.bg_phase < 0) | (self.bg_phase >= k)):
            raise TwinsetError(f"{bp}: phase values must be in 0..{k - 1}")
        try:
            self.scenes = json.loads(bmeta.get("scenes", "null"))
            self.sensor = json.loads(bmeta.get("sensor", "{}"))
        except json.JSONDecodeError as e:
            raise TwinsetError(f"{bp}: metadata scenes/sensor is not JSON ({e})") from None
        if not isinstance(self.scenes, list) or len(self.scenes) != b or not all(isinstance(s, str) for s in self.scenes):
            raise TwinsetError(f"{bp}: metadata 'scenes' must be a JSON list of {b} scene names")
        self.meta_backgrounds, self.meta_instances = bmeta, imeta

        off = inst["offsets"]
        n = off.shape[0] - 1
        self.ray, self.range_m, self.inst_intensity = inst["ray"], inst["range_m"], inst["intensity"]
        self.inst_phase, self.box, self.tight = inst["phase"], inst["box"], inst["tight"]
        m = self.ray.shape[0]
        if n < 0 or off[0] != 0 or off[-1] != m or np.any(np.diff(off) < 0):
            raise TwinsetError(f"{ip}: offsets must start at 0, never decrease and end at the {m} returns")
        if self.range_m.shape != (m,) or self.inst_intensity.shape != (m,):
            raise TwinsetError(f"{ip}: range_m and intensity must have the {m} entries of ray")
        if self.inst_phase.shape != (n,) or self.box.shape != (n, 7) or self.tight.shape != (n, 3):
            raise TwinsetError(f"{ip}: phase [N], box [N, 7], tight [N, 3] expected with N = {n}")
        if np.any((self.inst_phase < 0) | (self.inst_phase >= k)):
            raise TwinsetError(f"{ip}: phase values must be in 0..{k - 1} (the backgrounds' phases)")
        if np.any((self.ray < 0) | (self.ray >= r)):
            raise TwinsetError(f"{ip}: ray indices must be in 0..{r - 1}")
        if not np.all(np.isfinite(self.range_m) & (self.range_m > 0)):
            raise TwinsetError(f"{ip}: range_m must be finite and > 0")
        if not np.all(np.isfinite(self.box)) or np.any(self.box[:, 3:6] <= 0):
            raise TwinsetError(f"{ip}: box must be finite with positive sizes")
        self.offsets = off
        self.num_instances = n
        self.returns = np.diff(off)
        # Optional (added by the twin's writer): the ground's depth below the sensor per
        # background; instances whose box bottom is under it are never inserted there.
        self.sensor_height = None
        if "sensor_height_m" in bmeta:
            try:
                h = np.asarray(json.loads(bmeta["sensor_height_m"]), dtype=np.float64)
            except (json.JSONDecodeError, TypeError, ValueError) as e:
                raise TwinsetError(f"{bp}: metadata sensor_height_m is not a JSON list of numbers ({e})") from None
            if h.shape != (b,):
                raise TwinsetError(f"{bp}: metadata sensor_height_m has {h.size} entries, expected {b}")
            self.sensor_height = h

    @property
    def num_backgrounds(self) -> int:
        return int(self.range_cm.shape[0])

    @property
    def rays(self) -> int:
        return int(self.dirs.shape[1])

    def instance_points(self, i: int) -> np.ndarray:
        """(n, 4) points of instance i alone: dirs[phase][ray] * range, intensity."""
        s, e = int(self.offsets[i]), int(self.offsets[i + 1])
        d = self.dirs[self.inst_phase[i]][self.ray[s:e]].astype(np.float64)
        out = np.empty((e - s, 4), dtype=np.float32)
        out[:, :3] = d * self.range_m[s:e, None].astype(np.float64)
        out[:, 3] = self.inst_intensity[s:e]
        return out

    # ---- splits ------------------------------------------------------------------------
    def split(self, val_fraction: float, val_scenes: Sequence[str] = (),
              split_by: str = "sequence") -> Dict[str, Dict[str, np.ndarray]]:
        """{"train"|"val"|"all": {"backgrounds": idx, "instances": idx}}.

        Backgrounds: the scenes named in val_scenes go to validation; else with split_by
        "sequence" the last max(1, round(val_fraction * n)) of each scene name's n backgrounds
        (index order), with "scene" the last max(1, round(val_fraction * S)) of the S scene
        names in sorted order (a single scene name falls back to "sequence").
        Instances (independent draws of the twin) split within each phase: every m-th one
        (m = round(1 / val_fraction)) goes to validation, so both splits have every phase."""
        b_all = np.arange(self.num_backgrounds)
        i_all = np.arange(self.num_instances)
        out = {"all": {"backgrounds": b_all, "instances": i_all}}
        if val_fraction <= 0 and not val_scenes:
            out["train"] = out["all"]
            out["val"] = {"backgrounds": b_all[:0], "instances": i_all[:0]}
            return out
        names = sorted(set(self.scenes))
        scene = np.asarray(self.scenes)
        if val_scenes:
            unknown = sorted(set(val_scenes) - set(names))
            if unknown:
                raise TwinsetError(f"{self.directory}: val_scenes {unknown} are not in the twinset's scenes {names}")
            is_val = np.isin(scene, list(val_scenes))
        elif split_by == "scene" and len(names) >= 2:
            nval = min(len(names) - 1, max(1, int(round(val_fraction * len(names)))))
            is_val = np.isin(scene, names[-nval:])
        elif split_by in ("scene", "sequence"):
            is_val = np.zeros(len(b_all), dtype=bool)
            for name in names:
                idx = np.nonzero(scene == name)[0]
                nval = min(len(idx) - 1, max(1, int(round(val_fraction * len(idx)))))
                if nval > 0:
                    is_val[idx[len(idx) - nval:]] = True
        else:
            raise ValueError(f"split_by {split_by!r} must be sequence or scene")
        if is_val.all():
            raise TwinsetError(f"{self.directory}: the validation split takes every background")
        m = max(2, int(round(1.0 / val_fraction))) if val_fraction > 0 else 5
        inst_val = np.zeros(self.num_instances, dtype=bool)
        for k in np.unique(self.inst_phase):
            idx = np.nonzero(self.inst_phase == k)[0]
            inst_val[idx[m - 1::m]] = True
        out["train"] = {"backgrounds": b_all[~is_val], "instances": i_all[~inst_val]}
        out["val"] = {"backgrounds": b_all[is_val], "instances": i_all[inst_val]}
        return out

    # ---- composition -------------------------------------------------------------------
    def boxes_overlap(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Conservative overlap test of two label boxes: bounding circles in BEV and z spans."""
        ra = 0.5 * math.hypot(float(a[3]), float(a[4]))
        rb = 0.5 * math.hypot(float(b[3]), float(b[4]))
        bev = (float(a[0]) - float(b[0])) ** 2 + (float(a[1]) - float(b[1])) ** 2 < (ra + rb) ** 2
        z = abs(float(a[2]) - float(b[2])) < 0.5 * (float(a[5]) + float(b[5]))
        return bev and z

    def instance_layers(self) -> np.ndarray:
        """(N,) altitude layer of each instance's box centre: the writer's metadata "layers"
        ({"count", "height_m", "z_min_m"}) where present, else 1 m bins from z = -10.5 m."""
        count, height, z_min = 21, 1.0, -10.5
        if "layers" in self.meta_instances:
            try:
                m = json.loads(self.meta_instances["layers"])
                count, height, z_min = int(m["count"]), float(m["height_m"]), float(m["z_min_m"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
                raise TwinsetError(f"{self.directory}/instances.safetensors: metadata layers is not "
                                   f"{{count, height_m, z_min_m}} ({e})") from None
        z = self.box[:, 2].astype(np.float64)
        return np.clip(np.floor((z - z_min) / height), 0, max(count - 1, 0)).astype(np.int64)

    def plan(self, rng: np.random.Generator, background: int, candidates: np.ndarray, count: int,
             layer_balance: float = 0.0) -> List[int]:
        """Up to `count` instances from candidates with the background's phase, pairwise
        non-overlapping, in the order drawn. layer_balance in (0, 1]: draw without replacement
        with probability (1 - b) / n + b / (L * n_layer) per instance (L layers present among the
        candidates, n_layer of them in the instance's layer) instead of uniformly."""
        ph = self.bg_phase[background]
        cand = candidates[self.inst_phase[candidates] == ph]
        if self.sensor_height is not None:
            bottom = self.box[cand, 2].astype(np.float64) - 0.5 * self.box[cand, 5]
            cand = cand[bottom > -self.sensor_height[background]]
        chosen: List[int] = []
        if count <= 0 or cand.size == 0:
            return chosen
        if layer_balance > 0:
            if getattr(self, "_layers", None) is None:
                self._layers = self.instance_layers()
            lay = self._layers[cand]
            _, inv, per = np.unique(lay, return_inverse=True, return_counts=True)
            p = (1.0 - layer_balance) / cand.size + layer_balance / (per.size * per[inv])
            order = rng.choice(cand, size=min(cand.size, 8 * count + 8), replace=False, p=p / p.sum())
        else:
            order = rng.permutation(cand)[: 8 * count + 8]
        for i in order:
            if all(not self.boxes_overlap(self.box[i], self.box[j]) for j in chosen):
                chosen.append(int(i))
                if len(chosen) == count:
                    break
        return chosen

    def compose(self, background: int, chosen: Sequence[int]) -> ComposedFrame:
        """Per-ray occlusion: the nearest non-zero range along each ray wins (the background on
        an exact tie). Points come out in ray order (the scan's arrival order)."""
        ph = int(self.bg_phase[background])
        cm = self.range_cm[background]
        bg_rays = np.nonzero(cm)[0]
        rays = [bg_rays.astype(np.int64)]
        ranges = [cm[bg_rays].astype(np.float64) / 100.0]
        inten = [self.bg_intensity[background][bg_rays]]
        owner = [np.full(bg_rays.size, -1, dtype=np.int64)]
        for g, i in enumerate(chosen):
            if int(self.inst_phase[i]) != ph:
                raise ValueError(f"instance {i} was traced with phase {self.inst_phase[i]}, background {background} "
                                 f"has phase {ph}")
            s, e = int(self.offsets[i]), int(self.offsets[i + 1])
            rays.append(self.ray[s:e].astype(np.int64))
            ranges.append(self.range_m[s:e].astype(np.float64))
            inten.append(self.inst_intensity[s:e])
            owner.append(np.full(e - s, g, dtype=np.int64))
        ray, rng_m = np.concatenate(rays), np.concatenate(ranges)
        it, own = np.concatenate(inten), np.concatenate(owner)
        seq = np.arange(ray.size)  # background first, then instances in order: the tie-break
        order = np.lexsort((seq, rng_m, ray))
        ray_s = ray[order]
        first = np.ones(ray_s.size, dtype=bool)
        first[1:] = ray_s[1:] != ray_s[:-1]
        win = order[first]  # ascending ray index
        d = self.dirs[ph][ray[win]].astype(np.float64)
        pts = np.empty((win.size, 4), dtype=np.float32)
        pts[:, :3] = d * rng_m[win, None]
        pts[:, 3] = it[win]
        point_owner = own[win]
        g = len(chosen)
        counts = np.bincount(point_owner[point_owner >= 0], minlength=g).astype(np.int64)[:g]
        idx = np.asarray(chosen, dtype=np.int64)
        return ComposedFrame(points=pts, boxes=self.box[idx].reshape(-1, 7).astype(np.float32),
                             num_points=counts, instance=idx, source=idx.copy(), point_owner=point_owner,
                             background=int(background), phase=ph)

    def compose_euclidean(self, background: int, targets: Sequence[int], sources: Sequence[int]) -> ComposedFrame:
        """Background points unchanged; each target's label box gets source's cluster, rotated
        about the source's centre by (target yaw - source yaw) and moved to the target centre."""
        ph = int(self.bg_phase[background])
        cm = self.range_cm[background]
        bg_rays = np.nonzero(cm)[0]
        d = self.dirs[ph][bg_rays].astype(np.float64)
        parts = [np.concatenate([(d * (cm[bg_rays].astype(np.float64) / 100.0)[:, None]).astype(np.float32),
                                 self.bg_intensity[background][bg_rays, None].astype(np.float32)], axis=1)]
        owners = [np.full(bg_rays.size, -1, dtype=np.int64)]
        counts = []
        for g, (t, s) in enumerate(zip(targets, sources)):
            p = self.instance_points(s).astype(np.float64)
            cs, ct = self.box[s].astype(np.float64), self.box[t].astype(np.float64)
            a = ct[6] - cs[6]
            c, sn = math.cos(a), math.sin(a)
            local = p[:, :3] - cs[None, :3]
            moved = np.stack([c * local[:, 0] - sn * local[:, 1], sn * local[:, 0] + c * local[:, 1], local[:, 2]],
                             axis=1) + ct[None, :3]
            parts.append(np.concatenate([moved, p[:, 3:4]], axis=1).astype(np.float32))
            owners.append(np.full(p.shape[0], g, dtype=np.int64))
            counts.append(p.shape[0])
        idx = np.asarray(targets, dtype=np.int64)
        return ComposedFrame(points=np.concatenate(parts), boxes=self.box[idx].reshape(-1, 7).astype(np.float32),
                             num_points=np.asarray(counts, dtype=np.int64), instance=idx,
                             source=np.asarray(sources, dtype=np.int64), point_owner=np.concatenate(owners),
                             background=int(background), phase=ph)


def frame_rng(seed: int, split: str, epoch: int, index: int, stream: int = 0) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), SPLIT_CODES[split], int(epoch), int(index),
                                                         int(stream)]))


class TwinsetFrames:
    """Frame i of one split: composition rules of data.mode (see the module docstring)."""

    def __init__(self, ts: Twinset, data_cfg, split: str, seed: int, num_frames: int = 0, mode: Optional[str] = None):
        self.ts, self.cfg, self.split_name, self.seed = ts, data_cfg, split, int(seed)
        self.mode = mode or data_cfg.mode
        if self.mode not in ("twin", "euclidean", "scenes"):
            raise ValueError(f"unknown data mode {self.mode!r}")
        sp = ts.split(data_cfg.val_fraction, data_cfg.val_scenes, data_cfg.split_by)[split]
        self.backgrounds = sp["backgrounds"]
        self.instances = sp["instances"][ts.returns[sp["instances"]] >= data_cfg.instance_min_returns]
        if self.backgrounds.size == 0:
            raise TwinsetError(f"{ts.directory}: split {split!r} has no backgrounds")
        self.num_frames = int(num_frames) if num_frames else int(self.backgrounds.size)
        # The euclidean pool: the first euclid_pool instances of the split that have at least
        # min_points returns (the "extracted" clusters); it ignores phases.
        good = self.instances[ts.returns[self.instances] >= max(1, data_cfg.min_points)]
        self.pool = good[: data_cfg.euclid_pool]
        self.epoch = 0
        self.hard = None  # (backgrounds, probabilities, share) of set_hard_negatives; None: off

    def set_hard_negatives(self, backgrounds: Sequence[int], weights: Sequence[float], share: float) -> None:
        """Hard-negative mining by background (ppdrone/hard_negatives.py checks the file): with
        probability `share` a training frame's background is drawn from `backgrounds` with
        probability proportional to `weights`, else it is the data order's as before. The draw
        uses its own stream of the frame's generator (stream 2), so everything else about the
        frame is drawn exactly as without it, and share 0 changes nothing."""
        if self.split_name != "train":
            raise ValueError(f"hard negatives weight training backgrounds only, not split {self.split_name!r}")
        b = np.asarray(backgrounds, dtype=np.int64).reshape(-1)
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"hard-negative share {share} must be in [0, 1]")
        if share == 0:
            self.hard = None
            return
        if b.size == 0 or b.shape != w.shape or not np.all(np.isfinite(w) & (w > 0)):
            raise ValueError("hard negatives need >= 1 background, each with a finite weight > 0")
        if not np.all(np.isin(b, self.backgrounds)):
            raise ValueError(f"hard-negative backgrounds {sorted(set(b.tolist()) - set(self.backgrounds.tolist()))} "
                             f"are not training backgrounds")
        self.hard = (b, w / w.sum(), float(share))

    def __len__(self) -> int:
        return self.num_frames

    def frame(self, index: int, epoch: Optional[int] = None) -> ComposedFrame:
        if not 0 <= index < self.num_frames:
            raise IndexError(f"frame {index} of {self.num_frames}")
        e = self.epoch if epoch is None else epoch
        if self.mode == "scenes" or self.split_name != "train":
            e = 0  # fixed compositions
        rng = frame_rng(self.seed, self.split_name, e, index)
        b = int(self.backgrounds[index % self.backgrounds.size])
        hard = False
        if self.hard is not None:  # set only on the training split (set_hard_negatives)
            hb, hp, share = self.hard
            hrng = frame_rng(self.seed, self.split_name, e, index, stream=2)
            if hrng.random() < share:
                b, hard = int(hb[hrng.choice(hb.size, p=hp)]), True
        lo, hi = self.cfg.drones_per_frame
        count = 0 if rng.random() < self.cfg.empty_fraction else int(rng.integers(lo, hi + 1))
        chosen = self.ts.plan(rng, b, self.instances, count, self.cfg.layer_balance if self.split_name == "train" else 0.0)
        if self.mode == "euclidean" and self.split_name == "train":
            if self.pool.size == 0:
                raise TwinsetError(f"{self.ts.directory}: no instance with >= {self.cfg.min_points} returns "
                                   f"for the euclidean pool")
            src_rng = frame_rng(self.seed, self.split_name, e, index, stream=1)
            sources = [int(s) for s in src_rng.choice(self.pool, size=len(chosen))]
            f = self.ts.compose_euclidean(b, chosen, sources)
        else:
            f = self.ts.compose(b, chosen)
        f.drones_requested = count
        f.hard_negative = hard
        return f


try:  # the Dataset needs torch; the reader and composer above do not
    import torch
    from torch.utils.data import Dataset

    from .anchors import make_anchors
    from .pillars import pillarize
    from .targets import TargetAssigner

    class TwinsetDataset(Dataset):
        """Composed frame i, pillarized, with targets: drones with >= min_points surviving
        returns are GTs, the rest ignore boxes. set_epoch(e) before each epoch's loader."""

        def __init__(self, cfg, twinset: Twinset, split: str, num_frames: int = 0, seed: Optional[int] = None,
                     mode: Optional[str] = None):
            self.cfg = cfg
            self.frames = TwinsetFrames(twinset, cfg.data, split, cfg.train.seed if seed is None else seed,
                                        num_frames, mode)
            self.assigner = TargetAssigner(cfg, make_anchors(cfg, dtype=torch.float64))
            self.with_targets = True  # False for validation (the anchor matching is most of a frame's cost)

        def set_epoch(self, epoch: int) -> None:
            self.frames.epoch = int(epoch)

        def __len__(self):
            return len(self.frames)

        def __getitem__(self, i: int) -> Dict:
            frame = self.frames.frame(int(i))
            pillars = pillarize(frame.points, self.cfg)
            easy = frame.num_points >= self.cfg.data.min_points
            if not self.with_targets:  # validation: the metrics need boxes and point counts only
                return {"frame": frame, "pillars": pillars, "targets": None}
            targets = self.assigner.assign(torch.from_numpy(frame.boxes[easy]),
                                           ignore_boxes=torch.from_numpy(frame.boxes[~easy]))
            targets.stats["drones"] = int(frame.boxes.shape[0])
            targets.stats["drones_hard"] = int((~easy).sum())
            targets.stats["drones_short"] = int(frame.drones_requested - frame.boxes.shape[0])
            targets.stats["hard_negative_frames"] = int(frame.hard_negative)
            return {"frame": frame, "pillars": pillars, "targets": targets}
except ImportError:  # pragma: no cover - numpy-only use
    pass
