"""Hard-negative mining by background (ppdrone/hard_negatives.py and the trainer's
--hard-negatives FILE --hard-negative-share P): the scorer's file, the sampler's draws, P = 0
changing nothing, and every refusal.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import json
import math
import os

import numpy as np
import pytest
import torch

import ppdrone.train as train_mod
from ppdrone import hard_negatives as hn
from ppdrone.config import DataConfig
from ppdrone.export import export_model, random_model
from ppdrone.train import TrainSetupError, load_checkpoint, run
from ppdrone.twinset import Twinset, TwinsetFrames
from twinset_setup import make_fake_twinset, tiny_twinset_config

# A random tiny model (seed 1) scores the fake twinset's backgrounds with a mix of 0 and a few
# detections at this threshold (and more at LOW): both kinds of background are in the file.
THRESHOLD, LOW = 0.8, 0.7


def score(args):
    """The scorer's CLI with one torch thread, the process's thread count restored after."""
    n = torch.get_num_threads()
    try:
        return hn.main(args + ["--threads", "1"])
    finally:
        torch.set_num_threads(n)


@pytest.fixture(scope="module")
def twinset(tmp_path_factory):
    return make_fake_twinset(tmp_path_factory, seed=4)


@pytest.fixture(scope="module")
def ts(twinset):
    return Twinset(twinset)


@pytest.fixture(scope="module")
def weights(twinset, tmp_path_factory):
    path = str(tmp_path_factory.mktemp("w") / "random_fp16.safetensors")
    export_model(random_model(tiny_twinset_config(twinset, {}), seed=1), path, fp16=True)  # F16, as shipped
    return path


@pytest.fixture(scope="module")
def scored(twinset, weights, tmp_path_factory):
    """The scorer's file for the training backgrounds at THRESHOLD (the CLI, one thread)."""
    out = str(tmp_path_factory.mktemp("hn") / "hn.json")
    assert score(["--twinset", twinset, "--weights", weights, "--out", out, "--threshold", str(THRESHOLD)]) == 0
    return out


def train_backgrounds(ts):
    return ts.split(0.2)["train"]["backgrounds"]


def write_file(path, ts, counts, **overrides):
    """A scorer-format file by hand: counts {background: detections} for the training split."""
    doc = {"format": hn.FILE_FORMAT, "twinset": ts.directory, "weights": "hand.safetensors", "threshold": 0.3,
           "num_backgrounds": ts.num_backgrounds, "backgrounds_sha256": hn.backgrounds_fingerprint(ts),
           "split": {"name": "train", "val_fraction": 0.2, "split_by": "sequence", "val_scenes": []},
           "complete": True,
           "backgrounds": [{"index": int(b), "detections": int(counts.get(int(b), 0)), "max_score": None}
                           for b in train_backgrounds(ts)]}
    doc.update(overrides)
    with open(path, "w") as f:
        json.dump(doc, f)
    return path


def frames_with(ts, twinset, path="", share=0.0, num_frames=30, seed=5):
    cfg = tiny_twinset_config(twinset, {})
    fr = TwinsetFrames(ts, cfg.data, "train", seed, num_frames)
    if path:
        hb, counts, _ = hn.load_for_training(path, ts, fr.backgrounds, share)
        fr.set_hard_negatives(hb, counts, share)
    return fr


# ---- the scorer -----------------------------------------------------------------------------
def test_scorer_writes_every_training_background_and_nothing_else(scored, ts, twinset, weights, tmp_path):
    doc = json.load(open(scored))
    train = train_backgrounds(ts)
    val = ts.split(0.2)["val"]["backgrounds"]
    # The trainer's own split (TwinsetDataset's frames) is the file's, index for index.
    ds = train_mod.make_datasets(tiny_twinset_config(twinset, {}), None)[0]
    assert [b["index"] for b in doc["backgrounds"]] == train.tolist() == ds.frames.backgrounds.tolist()
    assert not set(val.tolist()) & {b["index"] for b in doc["backgrounds"]} and val.size == 3
    assert doc["format"] == hn.FILE_FORMAT and doc["twinset"] == twinset and doc["weights"] == weights
    assert doc["threshold"] == THRESHOLD and doc["num_backgrounds"] == ts.num_backgrounds == 18
    assert doc["split"]["name"] == "train" and doc["split"]["backgrounds"] == 15 and doc["complete"] is True
    for b in doc["backgrounds"]:
        assert isinstance(b["detections"], int) and 0 <= b["detections"] <= 100
        assert len(b["boxes"]) == b["detections"]
        if b["detections"]:
            assert THRESHOLD <= b["max_score"] <= 1.0 and b["max_score"] == max(x[7] for x in b["boxes"])
            assert b["max_anchor_score"] >= b["max_score"] - 1e-6
        else:
            assert b["max_score"] is None
    counts = [b["detections"] for b in doc["backgrounds"]]
    assert 0 < sum(c > 0 for c in counts) < len(counts), counts  # both kinds (the test needs them)
    assert doc["summary"]["with_detections"] == sum(c > 0 for c in counts)
    assert doc["summary"]["detections"] == sum(counts)
    # A lower threshold keeps every detection of a higher one (greedy NMS keeps a box whatever
    # lower-scored boxes exist), so no background loses detections.
    low = str(tmp_path / "low.json")
    assert score(["--twinset", twinset, "--weights", weights, "--out", low, "--threshold", str(LOW)]) == 0
    low_counts = [b["detections"] for b in json.load(open(low))["backgrounds"]]
    assert all(l >= c for l, c in zip(low_counts, counts)) and sum(low_counts) > sum(counts)
    # The trainer reads it back: the backgrounds with detections and their counts.
    hb, hc, summary = hn.load_for_training(scored, ts, train, 0.3)
    assert hb.tolist() == [b["index"] for b in doc["backgrounds"] if b["detections"]]
    assert hc.tolist() == [c for c in counts if c]
    assert summary["with_detections"] == len(hb) and summary["file"] == scored and summary["share"] == 0.3


def test_scorer_default_threshold_and_a_sample(twinset, weights, tmp_path, ts):
    out = str(tmp_path / "sample.json")
    assert score(["--twinset", twinset, "--weights", weights, "--out", out, "--max-backgrounds", "4"]) == 0
    doc = json.load(open(out))
    assert doc["threshold"] == 0.3  # the weights' post.score_threshold
    assert [b["index"] for b in doc["backgrounds"]] == train_backgrounds(ts)[:4].tolist() and not doc["complete"]
    # A sample is not a training file.
    with pytest.raises(hn.HardNegativesError, match=r"background indices do not match: the file covers 4 of the 15"):
        hn.load_for_training(out, ts, train_backgrounds(ts), 0.3)


def test_scorer_device_option(twinset, weights, tmp_path, scored, capsys):
    out = str(tmp_path / "dev.json")
    with pytest.raises(SystemExit):
        score(["--twinset", twinset, "--weights", weights, "--out", out, "--device", "tpu"])
    assert "--device must be cpu or cuda[:N], got 'tpu'" in capsys.readouterr().err
    if not torch.cuda.is_available():  # this machine: a named error, exit 2, no file
        assert score(["--twinset", twinset, "--weights", weights, "--out", out, "--device", "cuda"]) == 2
        assert "--device cuda: torch sees no CUDA device" in capsys.readouterr().err
        assert not os.path.exists(out)
    # --device cpu, said explicitly, gives the default's file (the same detections).
    assert score(["--twinset", twinset, "--weights", weights, "--out", out, "--threshold", str(THRESHOLD),
                  "--device", "cpu"]) == 0
    a, b = json.load(open(out)), json.load(open(scored))
    assert a["device"] == "cpu" and a["backgrounds"] == b["backgrounds"]


# ---- the sampler ----------------------------------------------------------------------------
def test_share_one_draws_only_backgrounds_with_detections_in_proportion(ts, twinset, tmp_path):
    train = train_backgrounds(ts)
    counts = {int(train[1]): 1, int(train[6]): 3, int(train[12]): 6}
    path = write_file(str(tmp_path / "hn.json"), ts, counts)
    fr = frames_with(ts, twinset, path, share=1.0, num_frames=600)
    drawn = []
    for e in range(2):
        for i in range(600):
            f = fr.frame(i, e)
            assert f.hard_negative
            drawn.append(f.background)
    assert set(drawn) == set(counts)
    for b, c in counts.items():
        share = drawn.count(b) / len(drawn)
        assert abs(share - c / 10) < 0.04, (b, share, c / 10)  # sd ~0.014 at 1,200 draws


def test_share_half_replaces_about_half_and_leaves_the_rest_as_before(ts, twinset, tmp_path):
    train = train_backgrounds(ts)
    path = write_file(str(tmp_path / "hn.json"), ts, {int(train[2]): 2, int(train[9]): 5})
    plain = frames_with(ts, twinset, num_frames=200)
    half = frames_with(ts, twinset, path, share=0.5, num_frames=200)
    hard = 0
    for i in range(200):
        a, b = plain.frame(i, 1), half.frame(i, 1)
        if b.hard_negative:
            hard += 1
            assert b.background in (int(train[2]), int(train[9]))
        else:  # the draw has its own stream: the frame is exactly the one without the option
            assert a.background == b.background and np.array_equal(a.points, b.points)
            assert np.array_equal(a.boxes, b.boxes)
    assert 70 < hard < 130, hard


def test_share_zero_changes_no_frame(ts, twinset, scored):
    plain = frames_with(ts, twinset)
    zero = frames_with(ts, twinset, scored, share=0.0)
    assert zero.hard is None
    for e in range(3):
        for i in range(30):
            a, b = plain.frame(i, e), zero.frame(i, e)
            assert a.background == b.background and not b.hard_negative
            for x, y in ((a.points, b.points), (a.boxes, b.boxes), (a.num_points, b.num_points),
                         (a.instance, b.instance)):
                assert np.array_equal(x, y)


def run_cfg(twinset, path="", share=0.0):
    cfg = tiny_twinset_config(twinset, {"frames_per_epoch": 6, "epochs": 2, "seed": 5})
    cfg.data.hard_negatives, cfg.data.hard_negative_share = path, share
    return cfg.validate()


def test_training_with_share_zero_is_bit_for_bit_and_share_one_is_recorded(tmp_path, twinset, scored):
    plain = run(run_cfg(twinset), str(tmp_path / "plain"), device="cpu", max_iters=3, log=lambda s: None)
    zero = run(run_cfg(twinset, scored, 0.0), str(tmp_path / "zero"), device="cpu", max_iters=3, log=lambda s: None)
    for a, b in zip(plain["records"], zero["records"]):
        for k in ("loss", "cls_loss", "box_loss", "dir_loss", "grad_norm", "positives"):
            assert a[k] == b[k], k  # exactly
        assert b["hard_negative_frames"] == 0
    a = load_checkpoint(str(tmp_path / "plain" / "checkpoint_last.pt"))
    b = load_checkpoint(str(tmp_path / "zero" / "checkpoint_last.pt"))
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert "hard_negatives" not in a and b["hard_negatives"]["file"] == scored

    lines = []
    one = run(run_cfg(twinset, scored, 1.0), str(tmp_path / "one"), device="cpu", max_iters=2, log=lines.append)
    assert all(r["hard_negative_frames"] == 2 for r in one["records"])  # batch 2, every frame
    assert all(math.isfinite(r["loss"]) for r in one["records"])
    assert one["records"][0]["loss"] != plain["records"][0]["loss"]
    info = json.loads(lines[0])["data"]["hard_negatives"]
    doc = json.load(open(scored))
    assert info["file"] == scored and info["share"] == 1.0 and info["threshold"] == THRESHOLD
    assert info["with_detections"] == doc["summary"]["with_detections"] and info["backgrounds"] == 15
    cfg = json.load(open(str(tmp_path / "one" / "config.json")))
    assert cfg["data"]["hard_negatives"] == scored and cfg["data"]["hard_negative_share"] == 1.0
    assert load_checkpoint(str(tmp_path / "one" / "checkpoint_last.pt"))["hard_negatives"] == info


# ---- refusals -------------------------------------------------------------------------------
def refusal_cases(ts, tmp_path):
    train = train_backgrounds(ts).tolist()
    val = ts.split(0.2)["val"]["backgrounds"].tolist()
    ok = {train[0]: 2}
    entries = [{"index": b, "detections": 1} for b in train]
    cases = {
        "twinset size": (write_file(str(tmp_path / "size.json"), ts, ok, num_backgrounds=ts.num_backgrounds + 1),
                         0.3, r"twinset size does not match: the file scored a twinset of 19 backgrounds"),
        "another twinset": (write_file(str(tmp_path / "sha.json"), ts, ok, backgrounds_sha256="0" * 64),
                            0.3, r"scored another twinset of the same size"),
        "validation index": (write_file(str(tmp_path / "val.json"), ts, ok, backgrounds=entries +
                                        [{"index": val[0], "detections": 1}]),
                             0.3, rf"background indices \[{val[0]}\] \(1\) are not training backgrounds"),
        "missing index": (write_file(str(tmp_path / "missing.json"), ts, ok, backgrounds=entries[1:]),
                          0.3, rf"background indices do not match: the file covers 14 of the 15 training "
                               rf"backgrounds \(missing \[{train[0]}\]"),
        "out of range": (write_file(str(tmp_path / "range.json"), ts, ok, backgrounds=entries +
                                    [{"index": 18, "detections": 0}]),
                         0.3, r"background indices \[18\] are outside the twinset's 0..17"),
        "repeated": (write_file(str(tmp_path / "dup.json"), ts, ok, backgrounds=entries + entries[:1]),
                     0.3, rf"background indices \[{train[0]}\] appear more than once"),
        "bad count": (write_file(str(tmp_path / "neg.json"), ts, ok, backgrounds=[{"index": train[0],
                                                                                   "detections": -1}] + entries[1:]),
                      0.3, r"backgrounds\[0\] = .* needs an integer 'index' and an integer 'detections' >= 0"),
        "val split": (write_file(str(tmp_path / "split.json"), ts, ok, split={"name": "val"}),
                      0.3, r"scored the 'val' split; only training backgrounds may be weighted"),
        "no detections": (write_file(str(tmp_path / "none.json"), ts, {}),
                          0.3, r"no background has a detection \(threshold 0.3\): nothing to draw for "
                               r"--hard-negative-share 0.3"),
        "share above 1": (write_file(str(tmp_path / "p.json"), ts, ok), 1.5,
                          r"--hard-negative-share 1.5 must be in \[0, 1\]"),
        "share below 0": (write_file(str(tmp_path / "m.json"), ts, ok), -0.1,
                          r"--hard-negative-share -0.1 must be in \[0, 1\]"),
        "not the format": (write_file(str(tmp_path / "fmt.json"), ts, ok, format="other"),
                           0.3, r"not a ppdrone.hard_negatives file \(format 'other'"),
        "missing file": (str(tmp_path / "nope.json"), 0.3, r"no such file"),
    }
    with open(str(tmp_path / "broken.json"), "w") as f:
        f.write("{not json")
    cases["not JSON"] = (str(tmp_path / "broken.json"), 0.3, r"not a JSON file")
    return cases


CASES = ["twinset size", "another twinset", "validation index", "missing index", "out of range", "repeated",
         "bad count", "val split", "no detections", "share above 1", "share below 0", "not the format",
         "missing file", "not JSON"]


@pytest.mark.parametrize("case", CASES)
def test_refusals_name_the_file_and_the_problem(case, ts, tmp_path):
    path, share, message = refusal_cases(ts, tmp_path)[case]
    with pytest.raises(hn.HardNegativesError, match=message) as e:
        hn.load_for_training(path, ts, train_backgrounds(ts), share)
    assert str(e.value).startswith(f"--hard-negatives {path}: ")


def test_share_zero_with_no_detections_is_accepted(ts, tmp_path):
    path = write_file(str(tmp_path / "none.json"), ts, {})
    hb, hc, summary = hn.load_for_training(path, ts, train_backgrounds(ts), 0.0)
    assert hb.size == 0 and summary["with_detections"] == 0


def test_the_trainer_refuses_before_training(ts, twinset, tmp_path, capsys):
    train = train_backgrounds(ts).tolist()
    # Scored with another split (val fraction 0: every background): it names backgrounds this
    # run validates on.
    other = write_file(str(tmp_path / "other.json"), ts, {train[0]: 1}, backgrounds=[
        {"index": int(b), "detections": 1} for b in ts.split(0.0)["train"]["backgrounds"]])
    with pytest.raises(TrainSetupError, match=rf"--hard-negatives {other}: background indices .* are not training "
                                              rf"backgrounds of this run's split"):
        run(run_cfg(twinset, other, 0.3), str(tmp_path / "r"), device="cpu", log=lambda s: None)
    none = write_file(str(tmp_path / "none.json"), ts, {})
    args = ["--out", str(tmp_path / "c"), "--tiny", "--twinset", twinset, "--epochs", "1", "--frames", "2",
            "--device", "cpu", "--hard-negatives", none, "--hard-negative-share", "0.3"]
    assert train_mod.main(args) == 2
    err = capsys.readouterr().err
    assert f"ppdrone.train: error: --hard-negatives {none}: no background has a detection" in err
    assert not os.path.exists(str(tmp_path / "c" / "log.jsonl"))
    # P outside [0, 1] and P > 0 without a file: the command line refuses them (exit 2).
    for extra, message in ((["--hard-negatives", none, "--hard-negative-share", "1.5"],
                            f"--hard-negative-share) 1.5 must be in [0, 1] (hard-negatives file: {none})"),
                           (["--hard-negative-share", "0.3"], "needs data.hard_negatives (--hard-negatives FILE)")):
        with pytest.raises(SystemExit) as e:
            train_mod.main(args[:11] + extra)
        assert e.value.code == 2 and message in capsys.readouterr().err
    # Hard negatives weight a twinset's backgrounds: refused with the synthetic source.
    cfg = run_cfg(twinset, none, 0.0)
    cfg.data.twinset = ""
    with pytest.raises(TrainSetupError, match=rf"--hard-negatives {none}: .* give --twinset"):
        run(cfg, str(tmp_path / "s"), device="cpu", log=lambda s: None)
    # Validation frames are never weighted.
    val = TwinsetFrames(ts, DataConfig(), "val", 0)
    with pytest.raises(ValueError, match="training backgrounds only"):
        val.set_hard_negatives([train[0]], [1], 0.5)


def test_resume_refuses_a_changed_file(ts, twinset, tmp_path):
    train = train_backgrounds(ts).tolist()
    path = write_file(str(tmp_path / "hn.json"), ts, {train[0]: 1, train[3]: 2})
    out = str(tmp_path / "r")
    run(run_cfg(twinset, path, 0.5), out, device="cpu", max_iters=1, log=lambda s: None)
    write_file(path, ts, {train[0]: 1, train[3]: 5})
    with pytest.raises(TrainSetupError, match=r"checkpoint_last.pt was written with hard negatives .* \(the file "
                                              r"changed\?\)"):
        run(run_cfg(twinset, path, 0.5), out, device="cpu", resume=True, log=lambda s: None)
