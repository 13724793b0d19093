"""ppdrone.retag: the config in a weights file's metadata rewritten, the tensors byte for byte the
same; bad thresholds, foreign files and absolute paths refused with a message.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import json

import numpy as np
import pytest

from ppdrone import safetensors_io
from ppdrone.config import Config, tiny_config
from ppdrone.export import export_model, random_model
from ppdrone.retag import main, retag


def exported(tmp_path):
    """A tiny model whose config names its twinset by an absolute path, as a GPU call writes it."""
    cfg = tiny_config()
    cfg.data.twinset = str(tmp_path / "build-data" / "twinset60k")
    model = random_model(cfg, 3)
    path = str(tmp_path / "best.safetensors")
    export_model(model, path, fp16=True)
    return path


def test_rewrites_config_keeps_tensors(tmp_path):
    src = exported(tmp_path)
    dst = str(tmp_path / "shipped.safetensors")
    out = retag(src, dst, score_threshold=0.3, twinset="build-data/twinset60k")
    assert out["score_threshold"] == 0.3 and out["twinset"] == "build-data/twinset60k"
    t0, m0 = safetensors_io.load_file(src)
    t1, m1 = safetensors_io.load_file(dst)
    assert sorted(t0) == sorted(t1)
    for k in t0:
        assert t0[k].dtype == t1[k].dtype and np.array_equal(t0[k], t1[k]), k
    c0, c1 = Config.from_json(m0["config"]), Config.from_json(m1["config"])
    assert c1.post.score_threshold == 0.3 and c1.data.twinset == "build-data/twinset60k"
    c0.post.score_threshold, c0.data.twinset = 0.3, "build-data/twinset60k"
    assert json.loads(c0.to_json()) == json.loads(c1.to_json())  # nothing else changed
    assert {k: v for k, v in m0.items() if k != "config"} == {k: v for k, v in m1.items() if k != "config"}
    assert str(tmp_path).encode() not in open(dst, "rb").read()


def test_hard_negatives_path(tmp_path):
    """A mined run names its hard-negatives file by the GPU machine's path: refused until renamed."""
    cfg = tiny_config()
    cfg.data.twinset = "build-data/twinset_bg2000"
    cfg.data.hard_negatives = str(tmp_path / "run" / "hard_negatives.json")
    cfg.data.hard_negative_share = 0.3
    src = str(tmp_path / "mined.safetensors")
    export_model(random_model(cfg, 5), src, fp16=True)
    dst = str(tmp_path / "shipped.safetensors")
    with pytest.raises(ValueError, match=r"config\.data\.hard_negatives = "):
        retag(src, dst, score_threshold=0.25)
    with pytest.raises(ValueError, match="not ''"):
        retag(src, dst, hard_negatives="")
    assert not (tmp_path / "shipped.safetensors").exists()
    out = retag(src, dst, score_threshold=0.25, hard_negatives="build-train/run/hard_negatives.json")
    assert out["hard_negatives"] == "build-train/run/hard_negatives.json"
    c1 = Config.from_json(safetensors_io.load_file(dst)[1]["config"])
    assert c1.data.hard_negatives == "build-train/run/hard_negatives.json"
    assert c1.data.hard_negative_share == 0.3 and c1.post.score_threshold == 0.25
    assert str(tmp_path).encode() not in open(dst, "rb").read()


def test_refusals(tmp_path, capsys):
    src = exported(tmp_path)
    dst = str(tmp_path / "x.safetensors")
    with pytest.raises(ValueError, match=r"must lie in \(0, 1\)"):
        retag(src, dst, score_threshold=1.5, twinset="t")
    with pytest.raises(ValueError, match=r"absolute paths \(config\.data\.twinset = "):
        retag(src, dst, score_threshold=0.3)  # the twinset is still the absolute one
    foreign = str(tmp_path / "foreign.safetensors")
    safetensors_io.save_file(foreign, {"a": np.zeros(2, np.float32)}, {"producer": "someone else"})
    with pytest.raises(ValueError, match="no 'config'"):
        retag(foreign, dst)
    assert not (tmp_path / "x.safetensors").exists()
    assert main([src, dst, "--score-threshold", "0"]) == 1
    assert "ppdrone.retag:" in capsys.readouterr().err
    assert main([src, dst, "--twinset", "build-data/t"]) == 0
