"""The one description of the network: geometry, layers, anchors, box coder, losses, training.

Interpreter: any python3 with torch >= 1.13 (this module itself needs only the standard library).

Everything the C++ detector needs to rebuild the network is here, and export.py writes
`Config.to_json()` into the safetensors "__metadata__" under the key "config", so the weights
file carries its own description. Keep every field JSON-native (numbers, strings, lists, bools).

Derived quantities (grid sizes, anchor layer centres, head channel counts) are methods, not
fields, so a config read back from a file cannot disagree with itself.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any, Dict, List

FORMAT_NAME = "scatterconv-pointpillars-drone"
FORMAT_VERSION = 1


@dataclass
class PillarConfig:
    # [x_min, y_min, z_min, x_max, y_max, z_max] in metres; sensor at the origin looking along +x.
    point_cloud_range: List[float] = field(
        default_factory=lambda: [0.0, -40.32, -10.5, 80.64, 40.32, 10.5])
    pillar_size: List[float] = field(default_factory=lambda: [0.16, 0.16])  # [x, y]
    max_points_per_pillar: int = 100
    max_pillars: int = 12000
    # False zeroes the intensity feature (for sensors or simulators whose intensity differs).
    use_intensity: bool = True
    # Multiplies the intensity before it becomes a feature (e.g. 1/255 for Livox reflectivity
    # read from LAS); the synthetic source already gives [0, 1].
    intensity_scale: float = 1.0
    num_point_features: int = 9  # x, y, z, i, dx_mean, dy_mean, dz_mean, dx_centre, dy_centre
    pfn_channels: int = 64


@dataclass
class BackboneConfig:
    layer_nums: List[int] = field(default_factory=lambda: [4, 6, 6])  # convs per block
    layer_strides: List[int] = field(default_factory=lambda: [2, 2, 2])  # of each block's first conv
    num_filters: List[int] = field(default_factory=lambda: [64, 128, 256])
    upsample_strides: List[int] = field(default_factory=lambda: [1, 2, 4])  # kernel == stride
    num_upsample_filters: List[int] = field(default_factory=lambda: [128, 128, 128])
    bn_eps: float = 1e-3
    bn_momentum: float = 0.01


@dataclass
class AnchorConfig:
    num_layers: int = 21
    layer_height: float = 1.0
    # Altitude (z) of the sensor in the frame; the layers are centred on it.
    sensor_z: float = 0.0
    size: List[float] = field(default_factory=lambda: [1.6, 1.6, 1.0])  # l, w, h
    rotations_deg: List[float] = field(default_factory=lambda: [0.0, 90.0])
    matched_threshold: float = 0.4
    unmatched_threshold: float = 0.35
    # Each GT also takes its best anchor(s) as positive, even below matched_threshold.
    force_best_anchor: bool = True


@dataclass
class BoxCoderConfig:
    # SECOND / PointPillars residuals: (dx, dy) / anchor diagonal, dz / anchor h, log size
    # ratios, raw yaw difference (periodicity handled by the sin-difference loss and the
    # direction classifier).
    name: str = "second_residual"
    code_size: int = 7
    num_dir_bins: int = 2
    dir_offset: float = math.pi / 4
    dir_limit_offset: float = 0.0


@dataclass
class LossConfig:
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    smooth_l1_beta: float = 1.0 / 9.0
    code_weights: List[float] = field(default_factory=lambda: [1.0] * 7)
    cls_weight: float = 1.0
    loc_weight: float = 2.0
    dir_weight: float = 0.2


@dataclass
class PostConfig:
    score_threshold: float = 0.3
    nms_pre_max: int = 1000  # highest-scoring candidates kept before NMS
    nms_iou_threshold: float = 0.1  # BEV rotated IoU above this suppresses (strictly greater)
    max_detections: int = 100


@dataclass
class TrainConfig:
    lr: float = 1e-3  # one-cycle peak
    batch_size: int = 4
    epochs: int = 128
    weight_decay: float = 0.01  # decoupled (AdamW form of Adam)
    pct_start: float = 0.4
    div_factor: float = 10.0
    final_div_factor: float = 1e4
    base_momentum: float = 0.85  # one-cycle cycles Adam's beta1 between these
    max_momentum: float = 0.95
    grad_clip_norm: float = 10.0
    # Synthetic frames per epoch; for a twinset 0 means one frame per training background.
    frames_per_epoch: int = 256
    seed: int = 0
    # Early stopping on the validation F1 (3D IoU >= eval_iou, drones with >= data.min_points):
    # stop after this many validated epochs without a better F1 (0: never stop early).
    early_stop_patience: int = 10
    eval_iou: float = 0.3
    # Operating point: when non-empty, validation also scores these score thresholds; the best
    # epoch is chosen by the best F1 over them, and its checkpoint's (and export's)
    # post.score_threshold becomes the threshold that gave it. Empty: post.score_threshold only.
    tune_thresholds: List[float] = field(default_factory=list)
    val_every: int = 1  # epochs between validations (the last epoch is always validated)


@dataclass
class DataConfig:
    """Where the training frames come from (ppdrone/twinset.py; docs/training.md)."""
    # A twinset directory (backgrounds.safetensors + instances.safetensors); empty: the
    # synthetic source of data_synthetic.py.
    twinset: str = ""
    # twin: instances composed into backgrounds with per-ray occlusion, re-composed every epoch;
    # euclidean: the same backgrounds and insertion boxes, but the points are a pooled
    # instance's cluster rigidly moved there (no scan pattern, no occlusion);
    # scenes: the twin composition of epoch 0 only (fixed frames, no re-composition).
    mode: str = "twin"
    min_points: int = 10  # drones with fewer surviving returns are hard cases (ignored)
    drones_per_frame: List[int] = field(default_factory=lambda: [1, 4])  # inclusive, non-empty frames
    empty_fraction: float = 0.1  # share of frames with no drone
    val_fraction: float = 0.2
    # How backgrounds split into train / validation: "sequence": within every scene name, the
    # last val_fraction of its backgrounds in index order (the twin's backgrounds are each
    # their own procedural scene of a few kinds: validation then has every kind, other
    # scenes); "scene": the last val_fraction of the scene names, whole (held-out kinds).
    split_by: str = "sequence"
    val_scenes: List[str] = field(default_factory=list)  # explicit validation scene names (overrides)
    euclid_pool: int = 400  # instances whose clusters the euclidean mode reuses ("extracted drones")
    # Insert only instances with at least this many returns before occlusion (0: any). The
    # twin keeps far, sparse poses (its --min-hits 1): with 10 here they are not inserted,
    # since they could only be hard cases; occlusion still makes some inserted drones hard.
    instance_min_returns: int = 10
    # Share of each frame's draws that is balanced over altitude layers (0: every eligible
    # instance equally likely, as before; 1: every layer equally likely, then an instance of
    # it). The pattern puts most instances with >= 10 returns in the middle layers (z ~ 0, near
    # its axis); a model trained on that draw puts every drone there (docs/model.md).
    layer_balance: float = 0.0
    val_frames: int = 0  # 0: one per validation background (synthetic source: no validation)
    # Hard-negative mining by background (ppdrone/hard_negatives.py, docs/training.md): a JSON
    # file of false-positive counts per training background (the scorer's output) and the share
    # of training frames whose background is drawn from those with detections, in proportion
    # to their counts, instead of the data order's (0: off, every frame as before).
    hard_negatives: str = ""
    hard_negative_share: float = 0.0


@dataclass
class SyntheticConfig:
    # Drone bodies: points are sampled on the sensor-facing faces of this box (l, w, h).
    drone_size: List[float] = field(default_factory=lambda: [0.5, 0.7, 0.1])
    # Label box size; empty means the body box itself.
    label_size: List[float] = field(default_factory=list)
    drones_per_frame: List[int] = field(default_factory=lambda: [1, 3])  # inclusive
    drone_points: List[int] = field(default_factory=lambda: [12, 200])  # clipped range
    drone_points_at_10m: float = 400.0  # falls as 1 / r^2
    range_noise: float = 0.02  # metres, along the ray
    ground_points: int = 4000
    ground_z: List[float] = field(default_factory=lambda: [-9.8, -7.0])
    ground_tilt: float = 0.02  # max slope of the plane in x and y
    min_clearance: float = 1.0  # drone centre at least this far above the ground
    clutter_points: int = 300  # uniform noise points in the whole range
    margin: float = 1.0  # drone centres stay this far inside the x/y range


@dataclass
class Config:
    pillars: PillarConfig = field(default_factory=PillarConfig)
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    anchors: AnchorConfig = field(default_factory=AnchorConfig)
    box_coder: BoxCoderConfig = field(default_factory=BoxCoderConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    post: PostConfig = field(default_factory=PostConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)
    data: DataConfig = field(default_factory=DataConfig)
    format: str = FORMAT_NAME
    format_version: int = FORMAT_VERSION

    # ---- derived geometry --------------------------------------------------------------
    def grid_size(self) -> List[int]:
        """[nx, ny] pillars along x (columns) and y (rows)."""
        r, s = self.pillars.point_cloud_range, self.pillars.pillar_size
        return [int(round((r[3] - r[0]) / s[0])), int(round((r[4] - r[1]) / s[1]))]

    def block_grids(self) -> List[List[int]]:
        """[h, w] after each backbone block (3x3, pad 1, stride s: Conv2d's formula)."""
        nx, ny = self.grid_size()
        h, w, out = ny, nx, []
        for s in self.backbone.layer_strides:
            h, w = (h - 1) // s + 1, (w - 1) // s + 1
            out.append([h, w])
        return out

    def head_grid(self) -> List[int]:
        """[h, w] of the concat / head grid (rows along y, columns along x)."""
        b = self.block_grids()
        return [b[0][0] * self.backbone.upsample_strides[0], b[0][1] * self.backbone.upsample_strides[0]]

    def head_stride(self) -> int:
        """Pillars per head cell along each axis."""
        return self.grid_size()[0] // self.head_grid()[1]

    def num_anchors_per_location(self) -> int:
        return self.anchors.num_layers * len(self.anchors.rotations_deg)

    def head_channels(self) -> Dict[str, int]:
        a = self.num_anchors_per_location()
        return {"cls": a, "box": a * self.box_coder.code_size, "dir": a * self.box_coder.num_dir_bins}

    def layer_centers(self) -> List[float]:
        """z centre of each anchor layer: sensor_z + (l - (L - 1) / 2) * layer_height."""
        a = self.anchors
        return [a.sensor_z + (l - (a.num_layers - 1) / 2.0) * a.layer_height for l in range(a.num_layers)]

    def layer_bottom(self) -> float:
        a = self.anchors
        return a.sensor_z - a.num_layers * a.layer_height / 2.0

    # ---- validation --------------------------------------------------------------------
    def validate(self) -> "Config":
        p, b = self.pillars, self.backbone
        r = p.point_cloud_range
        if len(r) != 6 or not (r[3] > r[0] and r[4] > r[1] and r[5] > r[2]):
            raise ValueError(f"pillars.point_cloud_range {r} must be [x0, y0, z0, x1, y1, z1] with x1 > x0 etc.")
        nx, ny = self.grid_size()
        for axis, n, ext, size in (("x", nx, r[3] - r[0], p.pillar_size[0]), ("y", ny, r[4] - r[1], p.pillar_size[1])):
            if abs(n * size - ext) > 1e-6 * max(1.0, ext):
                raise ValueError(f"range extent along {axis} ({ext}) is not a whole number of pillars of {size}")
        if p.num_point_features != 9:
            raise ValueError("pillars.num_point_features must be 9 (the feature layout is fixed)")
        if p.max_points_per_pillar < 1 or p.max_pillars < 1:
            raise ValueError("pillars.max_points_per_pillar and max_pillars must be >= 1")
        n = len(b.layer_nums)
        for name in ("layer_strides", "num_filters", "upsample_strides", "num_upsample_filters"):
            if len(getattr(b, name)) != n:
                raise ValueError(f"backbone.{name} must have {n} entries like layer_nums")
        if any(k < 1 for k in b.layer_nums):
            raise ValueError("backbone.layer_nums must be >= 1 (the first conv of a block is the sparse one)")
        grids = self.block_grids()
        target = [grids[0][0] * b.upsample_strides[0], grids[0][1] * b.upsample_strides[0]]
        for i, (g, s) in enumerate(zip(grids, b.upsample_strides)):
            if [g[0] * s, g[1] * s] != target:
                raise ValueError(f"upsample {i}: grid {g} x stride {s} != {target}; all upsampled maps must share "
                                 f"one grid (choose a range/pillar size divisible by the total stride)")
        if nx % target[1] or ny % target[0] or nx // target[1] != ny // target[0]:
            raise ValueError(f"head grid {target} must divide the pillar grid {[ny, nx]} by one integer stride")
        a = self.anchors
        if a.num_layers < 1 or a.layer_height <= 0:
            raise ValueError("anchors.num_layers >= 1 and layer_height > 0 required")
        if not a.unmatched_threshold <= a.matched_threshold:
            raise ValueError("anchors.unmatched_threshold must be <= matched_threshold")
        if self.box_coder.code_size != 7 or self.box_coder.name != "second_residual":
            raise ValueError("only the 7-value second_residual box coder is defined")
        if self.box_coder.num_dir_bins != 2:
            raise ValueError("box_coder.num_dir_bins must be 2 (the decoder assumes a period of pi)")
        if len(self.loss.code_weights) != 7:
            raise ValueError("loss.code_weights must have 7 entries")
        d = self.data
        if d.mode not in ("twin", "euclidean", "scenes"):
            raise ValueError(f"data.mode {d.mode!r} must be twin, euclidean or scenes")
        if d.split_by not in ("sequence", "scene"):
            raise ValueError(f"data.split_by {d.split_by!r} must be sequence or scene")
        if len(d.drones_per_frame) != 2 or not 0 <= d.drones_per_frame[0] <= d.drones_per_frame[1]:
            raise ValueError(f"data.drones_per_frame {d.drones_per_frame} must be [min, max] with 0 <= min <= max")
        if not 0.0 <= d.empty_fraction <= 1.0 or not 0.0 <= d.val_fraction < 1.0:
            raise ValueError("data.empty_fraction must be in [0, 1] and data.val_fraction in [0, 1)")
        if not 0.0 <= d.layer_balance <= 1.0:
            raise ValueError(f"data.layer_balance {d.layer_balance} must be in [0, 1]")
        if not 0.0 <= d.hard_negative_share <= 1.0:
            raise ValueError(f"data.hard_negative_share (--hard-negative-share) {d.hard_negative_share} must be in "
                             f"[0, 1] (hard-negatives file: {d.hard_negatives or 'none'})")
        if d.hard_negative_share > 0 and not d.hard_negatives:
            raise ValueError(f"data.hard_negative_share (--hard-negative-share) {d.hard_negative_share} needs "
                             f"data.hard_negatives (--hard-negatives FILE)")
        if d.min_points < 0 or d.euclid_pool < 1 or d.val_frames < 0 or d.instance_min_returns < 0:
            raise ValueError("data.min_points, val_frames, instance_min_returns >= 0 and data.euclid_pool >= 1 required")
        t = self.train
        if t.batch_size < 1 or t.epochs < 1 or t.early_stop_patience < 0 or t.val_every < 1:
            raise ValueError("train.batch_size, epochs, val_every >= 1 and early_stop_patience >= 0 required")
        if any(not 0.0 < float(x) < 1.0 for x in t.tune_thresholds):
            raise ValueError(f"train.tune_thresholds {t.tune_thresholds} must lie in (0, 1)")
        if not 0.0 < t.eval_iou <= 1.0:
            raise ValueError(f"train.eval_iou {t.eval_iou} must be in (0, 1]")
        if self.format != FORMAT_NAME:
            raise ValueError(f"format {self.format!r} is not {FORMAT_NAME!r}")
        if self.format_version != FORMAT_VERSION:
            raise ValueError(f"format_version {self.format_version} is not {FORMAT_VERSION}")
        return self

    # ---- (de)serialisation -------------------------------------------------------------
    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self, indent=None) -> str:
        return json.dumps(self.to_dict(), indent=indent, sort_keys=True)

    @staticmethod
    def from_dict(d: Dict[str, Any]) -> "Config":
        known = {f.name for f in dataclasses.fields(Config)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown config keys: {sorted(unknown)}")
        cfg = Config()
        for name in known:
            if name not in d:
                continue
            current = getattr(cfg, name)
            if dataclasses.is_dataclass(current):
                sub_fields = {f.name for f in dataclasses.fields(current)}
                bad = set(d[name]) - sub_fields
                if bad:
                    raise ValueError(f"unknown keys in config section {name!r}: {sorted(bad)}")
                setattr(cfg, name, dataclasses.replace(current, **copy.deepcopy(d[name])))
            else:
                setattr(cfg, name, d[name])
        return cfg.validate()

    @staticmethod
    def from_json(text: str) -> "Config":
        return Config.from_dict(json.loads(text))

    @staticmethod
    def load(path: str) -> "Config":
        with open(path, "r", encoding="utf-8") as f:
            return Config.from_json(f.read())

    def save(self, path: str) -> None:
        with open(path, "w", encoding="utf-8") as f:
            f.write(self.to_json(indent=2) + "\n")


def default_config() -> Config:
    return Config().validate()


def tiny_config() -> Config:
    """A small network on a 20.48 m x 20.48 m x 7 m range (128 x 128 pillars, 7 layers) for
    tests and CPU smoke runs: the same structure, a fraction of the arithmetic."""
    cfg = Config()
    cfg.pillars.point_cloud_range = [0.0, -10.24, -3.5, 20.48, 10.24, 3.5]
    cfg.pillars.max_points_per_pillar = 32
    cfg.pillars.max_pillars = 4000
    cfg.pillars.pfn_channels = 16
    cfg.backbone.layer_nums = [2, 2, 2]
    cfg.backbone.num_filters = [16, 32, 32]
    cfg.backbone.num_upsample_filters = [16, 16, 16]
    cfg.anchors.num_layers = 7
    cfg.train.batch_size = 2
    cfg.train.frames_per_epoch = 4
    cfg.train.epochs = 1
    cfg.synthetic.ground_points = 300  # sparse enough that the head grid is not all active
    cfg.synthetic.ground_z = [-3.3, -2.5]
    cfg.synthetic.clutter_points = 40
    cfg.synthetic.min_clearance = 0.8
    return cfg.validate()
