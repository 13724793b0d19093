#!/usr/bin/env python3
"""Export a model to safetensors (tensor names and layouts: docs/weights.md).

Interpreter: any python3 with torch >= 1.13 (/usr/bin/python3 with Debian's python3-torch,
or a pip torch).

  python3 -m ppdrone.export --checkpoint OUT/checkpoint_last.pt --out model.safetensors [--fp16]
  python3 -m ppdrone.export --random --config cfg.json --seed 1 --out model.safetensors

Every tensor of the model's state_dict is written under its own name, in PyTorch's layout
(conv OIHW, transposed conv IOHW, linear (out, in)), except BN's num_batches_tracked (a
training counter the detector does not need). All tensors share one dtype: F32, or F16 with
--fp16. The metadata holds the whole config as JSON under "config".
"""
from __future__ import annotations

import argparse
import json
from typing import Dict, List, Tuple

import torch

from . import safetensors_io
from .config import FORMAT_NAME, FORMAT_VERSION, Config, default_config
from .model import PointPillarsDrone


def expected_tensors(cfg: Config) -> Dict[str, Tuple[int, ...]]:
    """Name -> shape of every tensor in an exported file, in the documented order."""
    pc, bb = cfg.pillars, cfg.backbone
    out: Dict[str, Tuple[int, ...]] = {}

    def bn(prefix, c):
        for k in ("weight", "bias", "running_mean", "running_var"):
            out[f"{prefix}.bn.{k}"] = (c,)

    out["pfn.linear.weight"] = (pc.pfn_channels, pc.num_point_features)
    bn("pfn", pc.pfn_channels)
    cin = pc.pfn_channels
    for b, (n, c) in enumerate(zip(bb.layer_nums, bb.num_filters)):
        for i in range(n):
            out[f"backbone.block{b}.conv{i}.weight"] = (c, cin if i == 0 else c, 3, 3)
            bn(f"backbone.block{b}.conv{i}", c)
        cin = c
    for b, (s, c, u) in enumerate(zip(bb.upsample_strides, bb.num_filters, bb.num_upsample_filters)):
        out[f"up{b}.weight"] = (c, u, s, s)
        bn(f"up{b}", u)
    cat = sum(bb.num_upsample_filters)
    for name, ch in cfg.head_channels().items():
        out[f"head.{name}.weight"] = (ch, cat, 1, 1)
        out[f"head.{name}.bias"] = (ch,)
    return out


def model_tensors(model: PointPillarsDrone, fp16: bool = False) -> Dict[str, torch.Tensor]:
    dtype = torch.float16 if fp16 else torch.float32
    sd = model.state_dict()
    tensors = {k: v.detach().to("cpu", dtype) for k, v in sd.items() if not k.endswith("num_batches_tracked")}
    expected = expected_tensors(model.cfg)
    if set(tensors) != set(expected):
        raise RuntimeError(f"state_dict names differ from the documented ones: "
                           f"extra {sorted(set(tensors) - set(expected))}, missing {sorted(set(expected) - set(tensors))}")
    for k, shape in expected.items():
        if tuple(tensors[k].shape) != shape:
            raise RuntimeError(f"{k}: shape {tuple(tensors[k].shape)} != documented {shape}")
    return tensors


def metadata(cfg: Config, fp16: bool, extra: Dict[str, str] = None) -> Dict[str, str]:
    meta = {"config": cfg.to_json(), "format": FORMAT_NAME, "format_version": str(FORMAT_VERSION),
            "dtype": "F16" if fp16 else "F32", "producer": "ppdrone.export"}
    meta.update(extra or {})
    return meta


def export_model(model: PointPillarsDrone, path: str, fp16: bool = False, extra_metadata=None) -> None:
    safetensors_io.save_file(path, model_tensors(model, fp16), metadata(model.cfg, fp16, extra_metadata))


def load_model(path: str, map_location="cpu") -> PointPillarsDrone:
    """Rebuilds a model (in eval mode, float32) from an exported file."""
    tensors, meta = safetensors_io.load_file(path)
    cfg = Config.from_json(meta["config"])
    model = PointPillarsDrone(cfg)
    state = model.state_dict()
    for k, shape in expected_tensors(cfg).items():
        if k not in tensors:
            raise ValueError(f"{path}: tensor {k!r} is missing")
        if tuple(tensors[k].shape) != shape:
            raise ValueError(f"{path}: tensor {k!r} has shape {tuple(tensors[k].shape)}, expected {shape}")
        state[k] = torch.from_numpy(tensors[k].astype("float32"))
    model.load_state_dict(state)
    return model.eval().to(map_location)


def randomize_batch_norm(model: torch.nn.Module, generator: torch.Generator) -> None:
    """Non-trivial BN statistics and affine parameters (a fresh BN folds to the identity,
    which would let a parity test pass with folding broken)."""
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                c = m.num_features
                m.weight.copy_(0.5 + torch.rand(c, generator=generator))
                m.bias.copy_(0.2 * torch.randn(c, generator=generator))
                m.running_mean.copy_(0.1 * torch.randn(c, generator=generator))
                m.running_var.copy_(0.5 + torch.rand(c, generator=generator))


def random_model(cfg: Config, seed: int) -> PointPillarsDrone:
    """A random-weight model whose activations stay O(1) through the whole depth (He-normal
    weights, randomised BN), so that parity fixtures exercise every layer rather than a head
    that sees only its bias."""
    from .sparse import MaskedConvBN
    torch.manual_seed(seed)
    model = PointPillarsDrone(cfg)
    g = torch.Generator().manual_seed(seed + 1)
    randomize_batch_norm(model, g)
    with torch.no_grad():
        w = model.pfn.linear.weight
        w.copy_(torch.randn(w.shape, generator=g) * (2.0 / w.shape[1]) ** 0.5 * 0.2)  # inputs are metres
        for m in model.modules():
            if isinstance(m, MaskedConvBN):
                w = m.weight
                fan_in = w.shape[0] if m.kind == "transposed" else w.shape[1] * w.shape[2] * w.shape[3]
                w.copy_(torch.randn(w.shape, generator=g) * (2.0 / fan_in) ** 0.5)
        for conv in (model.head.cls, model.head.box, model.head.dir):
            conv.weight.copy_(torch.randn(conv.weight.shape, generator=g) / conv.weight.shape[1] ** 0.5)
            conv.bias.copy_(0.1 * torch.randn(conv.bias.shape, generator=g))
        model.head.cls.bias.add_(-1.0)
        model.head.box.weight.mul_(0.1)  # residuals of O(0.1): decoded boxes stay box-like
    return model.eval()


def main(argv: List[str] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", help="a train.py checkpoint (.pt)")
    ap.add_argument("--random", action="store_true", help="export a random-weight model")
    ap.add_argument("--config", help="config JSON (with --random; default: the default config)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--fp16", action="store_true")
    args = ap.parse_args(argv)
    if args.checkpoint:
        from .train import load_checkpoint
        ckpt = load_checkpoint(args.checkpoint)
        cfg = Config.from_json(ckpt["config"])
        model = PointPillarsDrone(cfg)
        model.load_state_dict(ckpt["model"])
    elif args.random:
        cfg = Config.load(args.config) if args.config else default_config()
        model = random_model(cfg, args.seed)
    else:
        ap.error("give --checkpoint or --random")
    export_model(model, args.out, fp16=args.fp16)
    print(json.dumps({"out": args.out, "tensors": len(expected_tensors(model.cfg)), "fp16": args.fp16}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
