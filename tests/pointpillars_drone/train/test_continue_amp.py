"""Continuing training from exported weights (--init-weights), mixed precision (--amp) and the
speed changes of the training loop (one loader for all epochs, cached validation frames, one
active-site index per submanifold chain, the loss's device-side bookkeeping).

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import json
import math
import random

import numpy as np
import pytest
import torch

import ppdrone.train as train_mod
from ppdrone import safetensors_io
from ppdrone.config import tiny_config
from ppdrone.export import export_model, random_model
from ppdrone.loss import compute_loss
from ppdrone.model import PointPillarsDrone
from ppdrone.sparse import masked_batch_norm
from ppdrone.targets import Targets
from ppdrone.train import load_checkpoint, run
from twinset_setup import make_fake_twinset, tiny_twinset_config


@pytest.fixture(scope="module")
def twinset(tmp_path_factory):
    return make_fake_twinset(tmp_path_factory, seed=6)


def ts_cfg(twinset, **train):
    return tiny_twinset_config(twinset, {"frames_per_epoch": 4, "batch_size": 2, "epochs": 2, "seed": 9}, **train)


def quiet(s):
    pass


# ---- --init-weights ------------------------------------------------------------------------
@pytest.mark.parametrize("fp16", [False, True])
def test_init_weights_start_from_the_file_with_a_fresh_schedule(tmp_path, twinset, fp16):
    cfg = ts_cfg(twinset)
    first = run(cfg, str(tmp_path / "a"), device="cpu", log=quiet)
    assert first["iterations"] == 4
    trained = load_checkpoint(str(tmp_path / "a" / "checkpoint_last.pt"))["model"]
    path = str(tmp_path / "w.safetensors")
    m = PointPillarsDrone(cfg)
    m.load_state_dict(trained)
    export_model(m, path, fp16=fp16)
    # Another run's settings (epochs, lr) may differ; the weight sections may not.
    cfg2 = ts_cfg(twinset, epochs=3, lr=2e-3)
    zero = run(cfg2, str(tmp_path / "b"), device="cpu", max_iters=0, init_weights=path, log=quiet)
    assert zero["iterations"] == 0
    start = load_checkpoint(str(tmp_path / "b" / "checkpoint_last.pt"))
    tensors, _ = safetensors_io.load_file(path)
    assert {v.dtype.itemsize for v in tensors.values()} == {2 if fp16 else 4}
    for k, v in trained.items():
        if k.endswith("num_batches_tracked"):
            continue
        want = v.half().float() if fp16 else v  # F16 is the file's rounding, nothing more
        assert torch.equal(start["model"][k], want), k
    # The BN running statistics came from the file (not a fresh BN's 0 / 1).
    assert not torch.allclose(start["model"]["backbone.block0.conv0.bn.running_var"], torch.ones(1))
    # Fresh optimizer and schedule: the first step runs at the one-cycle start lr of cfg2.
    one = run(cfg2, str(tmp_path / "c"), device="cpu", max_iters=1, init_weights=path, log=quiet)
    assert abs(one["records"][0]["lr"] - cfg2.train.lr / cfg2.train.div_factor) < 1e-12
    ck = load_checkpoint(str(tmp_path / "c" / "checkpoint_last.pt"))
    assert ck["iteration"] == 1 and ck["scheduler"]["last_epoch"] == 1
    assert ck["scheduler"]["total_steps"] == 3 * 2  # cfg2's epochs x steps per epoch
    # Starting from trained weights, the loss of the first step is that of the trained model,
    # well below a fresh model's on the same batch.
    fresh = run(cfg2, str(tmp_path / "d"), device="cpu", max_iters=1, log=quiet)
    assert one["records"][0]["loss"] < fresh["records"][0]["loss"]


def test_init_weights_rejects_other_configs_and_bad_files(tmp_path, twinset):
    cfg = ts_cfg(twinset)
    path = str(tmp_path / "w.safetensors")
    export_model(random_model(cfg, 2), path)
    other = ts_cfg(twinset)
    other.pillars.use_intensity = False
    with pytest.raises(ValueError, match=r"pillars\.use_intensity: file True, this run False"):
        run(other, str(tmp_path / "x"), device="cpu", max_iters=0, init_weights=path, log=quiet)
    other = ts_cfg(twinset)
    other.backbone.num_filters = [8, 16, 24]
    other.validate()
    with pytest.raises(ValueError, match=r"backbone\.num_filters"):
        run(other, str(tmp_path / "y"), device="cpu", max_iters=0, init_weights=path, log=quiet)
    with pytest.raises(ValueError, match="no such file"):
        run(cfg, str(tmp_path / "z"), device="cpu", max_iters=0, init_weights=str(tmp_path / "nope"), log=quiet)
    # Not a ppdrone export (no config in the metadata).
    plain = str(tmp_path / "plain.safetensors")
    safetensors_io.save_file(plain, {"a": np.zeros(3, np.float32)}, {"format": "something"})
    with pytest.raises(ValueError, match="not a ppdrone.export weights file"):
        run(cfg, str(tmp_path / "p"), device="cpu", max_iters=0, init_weights=plain, log=quiet)
    # A tensor of the wrong shape, and one missing.
    tensors, meta = safetensors_io.load_file(path)
    bad = dict(tensors, **{"head.cls.bias": np.zeros(5, np.float32)})
    safetensors_io.save_file(str(tmp_path / "bad.safetensors"), bad, meta)
    with pytest.raises(ValueError, match=r"'head\.cls\.bias' has shape"):
        run(cfg, str(tmp_path / "q"), device="cpu", max_iters=0, init_weights=str(tmp_path / "bad.safetensors"),
            log=quiet)
    del bad["head.cls.bias"]
    safetensors_io.save_file(str(tmp_path / "miss.safetensors"), bad, meta)
    with pytest.raises(ValueError, match=r"missing \['head\.cls\.bias'\]"):
        run(cfg, str(tmp_path / "r"), device="cpu", max_iters=0, init_weights=str(tmp_path / "miss.safetensors"),
            log=quiet)
    # --resume goes on from a checkpoint; --init-weights starts anew: never both.
    with pytest.raises(ValueError, match="give one of them"):
        run(cfg, str(tmp_path / "s"), device="cpu", resume=True, init_weights=path, log=quiet)
    with pytest.raises(SystemExit):
        train_mod.main(["--out", str(tmp_path / "t"), "--tiny", "--device", "cpu", "--resume",
                        "--init-weights", path])
    # The command line reports a mismatch in one line and exits 2 (no traceback).
    assert train_mod.main(["--out", str(tmp_path / "u"), "--tiny", "--twinset", twinset, "--no-intensity",
                           "--device", "cpu", "--max-iters", "0", "--init-weights", path]) == 2


def test_init_weights_cli(tmp_path, twinset):
    cfg = ts_cfg(twinset)
    path = str(tmp_path / "w.safetensors")
    export_model(random_model(cfg, 3), path, fp16=True)
    args = ["--out", str(tmp_path / "c"), "--tiny", "--twinset", twinset, "--epochs", "1", "--frames", "2",
            "--batch-size", "2", "--device", "cpu", "--init-weights", path, "--max-iters", "0"]
    assert train_mod.main(args) == 0
    ck = load_checkpoint(str(tmp_path / "c" / "checkpoint_last.pt"))
    tensors, _ = safetensors_io.load_file(path)
    assert torch.equal(ck["model"]["head.box.weight"], torch.from_numpy(tensors["head.box.weight"].astype(np.float32)))


# ---- --amp ---------------------------------------------------------------------------------
def _cpu_bf16_autocast_works():
    try:
        cfg = tiny_config()
        layer = torch.nn.Conv2d(2, 2, 3)
        with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
            y = layer(torch.ones(1, 2, 5, 5))
            z = torch.nn.functional.conv_transpose2d(y, torch.ones(2, 2, 2, 2), stride=2)
        (y.float().sum() + z.float().sum()).backward()
        return y.dtype == torch.bfloat16 and cfg is not None, ""
    except Exception as e:  # an old CPU autocast without bfloat16 convolutions
        return False, f"{type(e).__name__}: {e}"


AMP_OK, AMP_WHY = _cpu_bf16_autocast_works()
needs_amp = pytest.mark.skipif(not AMP_OK, reason=f"torch {torch.__version__}: CPU bfloat16 autocast fails ({AMP_WHY})")


@needs_amp
def test_amp_runs_the_backbone_in_bfloat16_and_the_pfn_in_float32():
    cfg = tiny_config()
    torch.manual_seed(1)
    model = PointPillarsDrone(cfg).train()
    seen = {}
    model.pfn.register_forward_hook(lambda m, i, o: seen.__setitem__("pfn", o.dtype))
    model.backbone.block0.conv1.register_forward_hook(lambda m, i, o: seen.__setitem__("conv", o[0].dtype))
    from ppdrone.data_synthetic import SyntheticDroneDataset, collate
    batch = collate([SyntheticDroneDataset(cfg, 2, seed=4)[i] for i in range(2)])
    with train_mod.autocast("cpu", True):
        out = model(batch["features"], batch["num_points"], batch["coords"], 2)
    assert seen == {"pfn": torch.float32, "conv": torch.bfloat16} and out["cls"].dtype == torch.bfloat16
    assert all(p.dtype == torch.float32 for p in model.parameters())
    assert model.backbone.block0.conv1.bn.running_mean.dtype == torch.float32


def test_batch_norm_of_bfloat16_rows_uses_float32_statistics():
    g = torch.Generator().manual_seed(5)
    rows = (3.0 + torch.randn(4000, 6, generator=g, dtype=torch.float64)).to(torch.bfloat16)
    a = torch.nn.BatchNorm1d(6, eps=1e-3, momentum=0.1).train()
    b = torch.nn.BatchNorm1d(6, eps=1e-3, momentum=0.1).train()
    got = masked_batch_norm(rows, a)
    assert got.dtype == torch.bfloat16
    ref = b(rows.float())  # float32 statistics of the same (bfloat16-valued) rows
    assert torch.equal(got, ref.to(torch.bfloat16))
    assert torch.equal(a.running_mean, b.running_mean) and torch.equal(a.running_var, b.running_var)


@needs_amp
def test_amp_training_run_follows_the_float32_run(tmp_path, twinset):
    cfg = ts_cfg(twinset)
    f32 = run(cfg, str(tmp_path / "f"), device="cpu", log=quiet)
    amp = run(cfg, str(tmp_path / "a"), device="cpu", amp=True, log=quiet)
    assert amp["iterations"] == f32["iterations"] == 4
    for a, f in zip(amp["records"], f32["records"]):
        assert math.isfinite(a["loss"]) and a["positives"] == f["positives"]
        assert a["active_sites"] == f["active_sites"]  # sites do not depend on precision
    # Same weights and batch at step 0: bfloat16 (8-bit mantissa) changes the loss a little,
    # and not at all would mean autocast did nothing.
    a0, f0 = amp["records"][0]["loss"], f32["records"][0]["loss"]
    assert 0 < abs(a0 - f0) < 0.03 * abs(f0), (a0, f0)
    ea = [json.loads(l) for l in open(str(tmp_path / "a" / "epochs.jsonl"))]
    assert all(e["val"] is not None and e["val"]["frames"] == 3 for e in ea)
    ck = load_checkpoint(str(tmp_path / "a" / "checkpoint_last.pt"))["model"]
    assert all(v.dtype in (torch.float32, torch.int64) for v in ck.values())


# ---- the speed changes keep the results -----------------------------------------------------
def test_workers_give_the_same_run_as_the_main_process(tmp_path, twinset):
    # One DataLoader with its workers serves all epochs ((epoch, index) keys); frames depend on
    # (seed, split, epoch, index) only, so 2 workers train exactly what the main process does.
    cfg = ts_cfg(twinset, epochs=2)
    a = run(cfg, str(tmp_path / "a"), device="cpu", workers=0, log=quiet)
    b = run(cfg, str(tmp_path / "b"), device="cpu", workers=2, log=quiet)
    assert [r["loss"] for r in a["records"]] == [r["loss"] for r in b["records"]]
    assert [(r["epoch"], r["step"]) for r in b["records"]] == [(e, s) for e in range(2) for s in range(2)]
    assert all(r["data_seconds"] >= 0 for r in b["records"])


def test_cached_validation_equals_fresh_frames(twinset):
    cfg = ts_cfg(twinset)
    train_ds, val_ds, _ = train_mod.make_datasets(cfg, None)
    torch.manual_seed(2)
    model = random_model(cfg, 4)
    ctx = train_mod.Dist()
    fresh = train_mod.validate(model, val_ds, cfg, torch.device("cpu"), ctx, 2)  # with targets, uncached
    calls = []
    orig = val_ds.__class__.__getitem__

    class Counting(val_ds.__class__):
        def __getitem__(self, i):
            calls.append(i)
            return orig(self, i)

    val_ds.__class__ = Counting
    val_ds.with_targets = False
    cached = train_mod.CachedItems(val_ds)
    first = train_mod.validate(model, cached, cfg, torch.device("cpu"), ctx, 2)
    second = train_mod.validate(model, cached, cfg, torch.device("cpu"), ctx, 2)
    assert fresh == first == second and fresh["tp"] + fresh["fn"] > 0
    assert sorted(calls) == list(range(len(val_ds)))  # each frame made once


def test_submanifold_chains_reuse_the_site_index():
    # The backbone passes one index through each block's submanifold convs; calling every
    # layer on its own (each computing its index) must give identical maps.
    cfg = tiny_config()
    torch.manual_seed(3)
    model = random_model(cfg, 5).train()
    g = torch.Generator().manual_seed(8)
    nx, ny = cfg.grid_size()
    mask = torch.rand(2, 1, ny, nx, generator=g) < 0.05
    x = torch.randn(2, cfg.pillars.pfn_channels, ny, nx, generator=g) * mask
    bb = model.backbone
    got = bb(x, mask)
    y, m = x, mask
    for b in range(bb.num_blocks):
        for i in range(bb.layer_nums[b]):
            y, m = getattr(getattr(bb, f"block{b}"), f"conv{i}")(y, m)
        assert torch.equal(got[b][0], y) and torch.equal(got[b][1], m), b


def test_loss_bookkeeping_on_the_device_matches_a_plain_count():
    cfg = tiny_config()
    a = cfg.num_anchors_per_location()
    h, w = cfg.head_grid()
    rng = random.Random(12)
    print("seed 12")
    targets, sites = [], []
    ref_active, ref_lost_gt = 0, 0
    for f in range(3):
        n_gt = rng.randint(1, 4)
        cells = rng.sample(range(h * w), 6)
        active_cells = set(rng.sample(cells, 3))
        pos = sorted({c * a + rng.randrange(a) for c in cells})
        pos_gt = [rng.randrange(n_gt) for _ in pos]
        labels = torch.zeros(h * w * a, dtype=torch.int8)
        labels[torch.tensor(pos)] = 1
        targets.append(Targets(labels=labels, pos_index=torch.tensor(pos), box_targets=torch.zeros(len(pos), 7),
                               dir_targets=torch.zeros(len(pos), dtype=torch.long), pos_gt=torch.tensor(pos_gt),
                               stats={"gt": n_gt, "gt_with_positive": len(set(pos_gt))}))
        for c in sorted(active_cells):
            sites.append([f, c // w, c % w])
        seen = {g for p, g in zip(pos, pos_gt) if p // a in active_cells}
        ref_active += sum(1 for p in pos if p // a in active_cells)
        ref_lost_gt += len(set(pos_gt)) - len(seen)
    sites = torch.tensor(sites)
    m = sites.shape[0]
    out = {"sites": sites, "site_index": sites[:, 0] * h * w + sites[:, 1] * w + sites[:, 2],
           "cls": torch.zeros(m, a), "box": torch.zeros(m, 7 * a), "dir": torch.zeros(m, 2 * a)}
    host = compute_loss(cfg, out, targets)
    dev = compute_loss(cfg, out, targets, host_counts=False)
    assert host["positives_active"] == ref_active and host["gt_lost_inactive"] == ref_lost_gt
    assert host["positives_lost_inactive"] == sum(t.pos_index.numel() for t in targets) - ref_active
    assert torch.is_tensor(dev["gt_lost_inactive"]) and int(dev["gt_lost_inactive"]) == ref_lost_gt
    assert ref_lost_gt > 0 and ref_active > 0  # the case exercises both counts


def test_profile_steps_write_a_table(tmp_path, twinset):
    cfg = ts_cfg(twinset, epochs=4, val_every=100)  # 2 steps an epoch; no validation before the end
    logged = []
    res = run(cfg, str(tmp_path / "p"), device="cpu", profile_steps=2, max_iters=7, log=logged.append)
    assert res["iterations"] == 7  # 5 warm-up steps, 2 profiled
    text = open(str(tmp_path / "p" / "profile.txt")).read()
    assert "over 2 training steps" in text and "Self CPU time total" in text
    assert sum(1 for line in text.splitlines() if line.strip().startswith("aten::")) >= 10
    assert any(s.startswith("profile of 2 steps") for s in logged)
