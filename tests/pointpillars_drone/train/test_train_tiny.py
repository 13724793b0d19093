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


# ---- twinset training: validation, best checkpoint, early stopping, time budget ----------
import json  # noqa: E402

import pytest  # noqa: E402

import ppdrone.train as train_mod  # noqa: E402
from ppdrone import export as export_mod  # noqa: E402
from ppdrone.export import load_model  # noqa: E402
from ppdrone.train import TrainSetupError  # noqa: E402
from twinset_setup import make_fake_twinset, tiny_twinset_config  # noqa: E402


@pytest.fixture(scope="module")
def twinset(tmp_path_factory):
    return make_fake_twinset(tmp_path_factory, seed=4)


def twinset_cfg(twinset, **train):
    return tiny_twinset_config(twinset, {"frames_per_epoch": 6, "epochs": 2, "seed": 5}, **train)


def test_twinset_run_validates_and_keeps_the_best(tmp_path, twinset):
    cfg = twinset_cfg(twinset)
    out = tmp_path / "t"
    res = run(cfg, str(out), device="cpu", log=lambda s: None)
    assert res["iterations"] == 6 and res["stopped"] is None
    epochs = [json.loads(l) for l in open(str(out / "epochs.jsonl"))]
    assert [e["epoch"] for e in epochs] == [0, 1]
    for e in epochs:
        v = e["val"]
        assert v["frames"] == 3  # one per validation background: the last of each fake scene's 6
        assert v["tp"] + v["fn"] > 0 and {"precision", "recall", "f1"} <= set(v)
        assert math.isfinite(e["loss"]) and e["train_seconds"] > 0
    recs = [json.loads(l) for l in open(str(out / "log.jsonl"))]
    assert len(recs) == 6 and all("drones_hard" in r and "drones" in r for r in recs)
    best = load_checkpoint(str(out / "checkpoint_best.pt"))
    assert best["epoch"] == res["best"]["epoch"]
    # The best file holds the best epoch's weights, loadable as an exported model.
    m = load_model(str(out / "model_best.safetensors"))
    for k, v in best["model"].items():
        if not k.endswith("num_batches_tracked"):
            assert torch.equal(m.state_dict()[k], v), k


def test_snapshots_keep_every_nth_validation_and_the_last_epoch(tmp_path, twinset):
    cfg = twinset_cfg(twinset, epochs=5, val_every=1)
    out = tmp_path / "snap"
    run(cfg, str(out), device="cpu", snapshot_every=2, log=lambda s: None)
    # Validations after epochs 0..4; every 2nd one (epochs 1 and 3) and the last (4).
    names = sorted(os.listdir(str(out / "snapshots")))
    assert names == ["epoch_001.pt", "epoch_003.pt", "epoch_004.pt"], names
    epochs = [json.loads(l) for l in open(str(out / "epochs.jsonl"))]
    last = load_checkpoint(str(out / "checkpoint_last.pt"))
    for n in names:
        snap = load_checkpoint(str(out / "snapshots" / n))
        e = int(n[6:9])
        assert snap["epoch"] == e and snap["val"] == epochs[e]["val"]
    # The last snapshot is the final weights; ppdrone.export reads a snapshot like a checkpoint.
    snap = load_checkpoint(str(out / "snapshots" / "epoch_004.pt"))
    for k, v in last["model"].items():
        assert torch.equal(snap["model"][k], v), k
    path = str(tmp_path / "s.safetensors")
    assert export_mod.main(["--checkpoint", str(out / "snapshots" / "epoch_003.pt"), "--out", path]) == 0
    m3 = load_model(path)
    s3 = load_checkpoint(str(out / "snapshots" / "epoch_003.pt"))["model"]
    assert any(not torch.equal(s3[k], v) for k, v in last["model"].items() if v.is_floating_point())
    for k, v in s3.items():
        if not k.endswith("num_batches_tracked"):
            assert torch.equal(m3.state_dict()[k], v), k
    with pytest.raises(ValueError, match="snapshot_every"):
        run(cfg, str(tmp_path / "neg"), device="cpu", snapshot_every=-1, log=lambda s: None)


def test_a_new_run_refuses_an_earlier_runs_directory(tmp_path, twinset):
    cfg = twinset_cfg(twinset, epochs=1)
    out = tmp_path / "again"
    run(cfg, str(out), device="cpu", log=lambda s: None)
    before = open(str(out / "epochs.jsonl")).read()
    with pytest.raises(TrainSetupError, match=r"holds an earlier run \(checkpoint_last.pt, checkpoint_best.pt, "
                                              r"epochs.jsonl, log.jsonl\)"):
        run(cfg, str(out), device="cpu", log=lambda s: None)
    assert open(str(out / "epochs.jsonl")).read() == before  # nothing appended


def test_early_stopping_on_validation_f1(tmp_path, twinset, monkeypatch):
    f1s = iter([0.2, 0.5, 0.4, 0.45, 0.3, 0.9])

    def fake_validate(model, ds, cfg, device, ctx, bs, thresholds=()):
        f = next(f1s)
        return {"tp": 1, "fp": 0, "fn": 0, "hard": 0, "ignored": 0, "frames": 1, "precision": f, "recall": f, "f1": f}

    monkeypatch.setattr(train_mod, "validate", fake_validate)
    cfg = twinset_cfg(twinset, epochs=6, early_stop_patience=2, frames_per_epoch=2)
    res = run(cfg, str(tmp_path / "e"), device="cpu", log=lambda s: None)
    # Best at epoch 1 (0.5); epochs 2 and 3 are worse: stop after epoch 3, never seeing 0.9.
    assert res["stopped"] == "early_stopping" and res["best"] == {"f1": 0.5, "epoch": 1, "stopped_early": True}
    assert res["epoch"] == 4 and res["iterations"] == 4


def test_time_budget_stops_and_resumes_exactly(tmp_path, twinset):
    cfg = twinset_cfg(twinset)
    straight = run(cfg, str(tmp_path / "s"), device="cpu", log=lambda s: None)
    stopped = run(cfg, str(tmp_path / "r"), device="cpu", max_minutes=0.0, log=lambda s: None)
    assert stopped["stopped"] == "max_minutes" and stopped["iterations"] == 0
    rest = run(cfg, str(tmp_path / "r"), device="cpu", resume=True, log=lambda s: None)
    assert rest["iterations"] == 6 and len(rest["records"]) == 6
    for a, b in zip(straight["records"], rest["records"]):
        assert abs(a["loss"] - b["loss"]) < 1e-6


@pytest.mark.parametrize("mode", ["euclidean", "scenes"])
def test_other_data_modes_train(tmp_path, twinset, mode):
    cfg = twinset_cfg(twinset, epochs=1, frames_per_epoch=4)
    cfg.data.mode = mode
    res = run(cfg, str(tmp_path / mode), device="cpu", max_iters=2, log=lambda s: None)
    assert res["iterations"] == 2 and all(math.isfinite(r["loss"]) for r in res["records"])


def test_cli_options_and_fp16_export(tmp_path, twinset):
    from ppdrone import export as export_mod
    from ppdrone import safetensors_io
    args = ["--out", str(tmp_path / "c"), "--tiny", "--twinset", twinset, "--no-intensity", "--epochs", "1",
            "--frames", "4", "--mode", "euclidean", "--patience", "3", "--device", "cpu"]
    assert train_mod.main(args) == 0
    cfg = tiny_config().__class__.load(str(tmp_path / "c" / "config.json"))
    assert cfg.pillars.use_intensity is False and cfg.data.mode == "euclidean" and cfg.data.twinset == twinset
    assert abs(cfg.pillars.intensity_scale - 1 / 255) < 1e-12 and cfg.train.early_stop_patience == 3
    f32, f16 = str(tmp_path / "f32.safetensors"), str(tmp_path / "f16.safetensors")
    ck = str(tmp_path / "c" / "checkpoint_best.pt")
    assert export_mod.main(["--checkpoint", ck, "--out", f32]) == 0
    assert export_mod.main(["--checkpoint", ck, "--out", f16, "--fp16"]) == 0
    t32, m32 = safetensors_io.load_file(f32)
    t16, m16 = safetensors_io.load_file(f16)
    assert m16["dtype"] == "F16" and all(v.dtype.itemsize == 2 for v in t16.values())
    assert os.path.getsize(f16) < 0.6 * os.path.getsize(f32)
    for k in t32:
        assert abs(t16[k].astype("float64") - t32[k]).max() <= 1e-3 * max(1.0, abs(t32[k]).max()), k


def test_threshold_sweep_equals_one_validation_per_threshold(twinset):
    """validate(thresholds=...) post-processes once at the lowest threshold; each threshold's
    counts must equal a separate validation with post.score_threshold set to it. The head's
    focal prior is replaced by random cls weights (bias 0) so that an untrained model's scores
    spread over the thresholds, site by site."""
    from ppdrone.model import PointPillarsDrone
    from ppdrone.train import Dist, make_datasets, validate
    cfg = twinset_cfg(twinset)
    torch.manual_seed(3)
    model = PointPillarsDrone(cfg)
    with torch.no_grad():
        model.head.cls.bias.zero_()
        model.head.cls.weight.normal_(0.0, 0.5)
    _, val, _ = make_datasets(cfg, None)
    val.with_targets = False
    ctx = Dist()
    ts = [0.45, 0.5, 0.55]
    swept = validate(model, val, cfg, torch.device("cpu"), ctx, 2, thresholds=ts)
    assert set(swept["by_threshold"]) == {"0.3", "0.45", "0.5", "0.55"}
    dets = []
    for t in [0.3] + ts:
        c = twinset_cfg(twinset)
        c.post.score_threshold = t
        one = validate(model, val, c, torch.device("cpu"), ctx, 2)
        got = swept["by_threshold"][f"{t:g}"]
        for k in ("tp", "fp", "fn", "hard", "ignored", "frames"):
            assert got[k] == one[k], (t, k, got[k], one[k])
        dets.append(one["tp"] + one["fp"])
    print("detections per threshold", dets)
    assert dets[0] > dets[-1] > 0  # the thresholds do cut detections, and leave some
    f1 = {t: (swept["by_threshold"][f"{t:g}"]["f1"] or -1.0) for t in [0.3] + ts}
    assert f1[swept["best_threshold"]] == max(f1.values())
    assert {k: swept[k] for k in ("tp", "fp", "fn")} == {k: swept["by_threshold"]["0.3"][k] for k in ("tp", "fp", "fn")}
