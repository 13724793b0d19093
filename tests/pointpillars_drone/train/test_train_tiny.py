"""A tiny training run on synthetic frames: finite losses, weights change, resume is exact.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import math
import os

import torch

from ppdrone.config import tiny_config
from ppdrone.train import load_checkpoint, run


def cfg_for_test():
    cfg = tiny_config()
    cfg.train.epochs = 2
    cfg.train.batch_size = 2
    cfg.train.frames_per_epoch = 4
    cfg.train.seed = 11
    return cfg


def test_tiny_training_run(tmp_path):
    cfg = cfg_for_test()
    torch.manual_seed(cfg.train.seed)
    from ppdrone.model import PointPillarsDrone
    initial = PointPillarsDrone(cfg).state_dict()  # what run() starts from (same seed)
    result = run(cfg, str(tmp_path / "a"), device="cpu", log=lambda s: None)
    recs = result["records"]
    assert result["iterations"] == 4 and len(recs) == 4
    assert all(math.isfinite(r["loss"]) for r in recs)
    assert all(r["positives_active"] > 0 for r in recs)
    ck = load_checkpoint(str(tmp_path / "a" / "checkpoint_last.pt"))
    changed = [k for k in initial if not torch.equal(initial[k], ck["model"][k])]
    assert "head.cls.weight" in changed and "backbone.block0.conv0.weight" in changed and "pfn.linear.weight" in changed
    for name in ("config.json", "log.jsonl", "model.safetensors"):
        assert os.path.exists(str(tmp_path / "a" / name))


def test_resume_gives_the_same_weights(tmp_path):
    cfg = cfg_for_test()
    straight = run(cfg, str(tmp_path / "s"), device="cpu", log=lambda s: None)
    part = run(cfg, str(tmp_path / "r"), device="cpu", max_iters=3, log=lambda s: None)
    assert part["iterations"] == 3
    rest = run(cfg, str(tmp_path / "r"), device="cpu", resume=True, log=lambda s: None)
    assert rest["iterations"] == 4 and len(rest["records"]) == 1
    assert abs(rest["records"][0]["loss"] - straight["records"][3]["loss"]) < 1e-6
    a = load_checkpoint(str(tmp_path / "s" / "checkpoint_last.pt"))["model"]
    b = load_checkpoint(str(tmp_path / "r" / "checkpoint_last.pt"))["model"]
    for k in a:
        assert torch.allclose(a[k].double(), b[k].double(), rtol=1e-5, atol=1e-6), k
