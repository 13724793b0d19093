"""Export round trip: names, shapes, dtypes and layouts as docs/weights.md says; config in metadata.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import json
import struct

import numpy as np
import pytest
import torch

from ppdrone import safetensors_io
from ppdrone.config import Config, default_config, tiny_config
from ppdrone.export import expected_tensors, export_model, load_model, random_model
from ppdrone.parity_dump import dump


def test_expected_names_default_config():
    names = expected_tensors(default_config())
    assert names["pfn.linear.weight"] == (64, 9)
    assert names["pfn.bn.running_var"] == (64,)
    assert names["backbone.block0.conv0.weight"] == (64, 64, 3, 3)
    assert names["backbone.block1.conv0.weight"] == (128, 64, 3, 3)
    assert names["backbone.block2.conv5.weight"] == (256, 256, 3, 3)
    assert "backbone.block0.conv4.weight" not in names and "backbone.block0.conv3.bn.bias" in names
    assert names["up0.weight"] == (64, 128, 1, 1)
    assert names["up1.weight"] == (128, 128, 2, 2)
    assert names["up2.weight"] == (256, 128, 4, 4)
    assert names["head.cls.weight"] == (42, 384, 1, 1) and names["head.cls.bias"] == (42,)
    assert names["head.box.weight"] == (294, 384, 1, 1) and names["head.dir.weight"] == (84, 384, 1, 1)
    n_convs = 4 + 6 + 6
    assert len(names) == 5 + 5 * n_convs + 5 * 3 + 6


@pytest.mark.parametrize("fp16", [False, True])
def test_round_trip(tmp_path, fp16):
    cfg = tiny_config()
    model = random_model(cfg, 1)
    path = str(tmp_path / "m.safetensors")
    export_model(model, path, fp16=fp16)
    raw = open(path, "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    assert n % 8 == 0
    header = json.loads(raw[8:8 + n])
    tensors, meta = safetensors_io.load_file(path)
    assert Config.from_json(meta["config"]).to_json() == cfg.to_json()
    assert meta["format"] == "scatterconv-pointpillars-drone" and meta["format_version"] == "1"
    assert meta["dtype"] == ("F16" if fp16 else "F32")
    exp = expected_tensors(cfg)
    assert set(tensors) == set(exp)
    for k, shape in exp.items():
        assert header[k]["dtype"] == meta["dtype"] and tuple(header[k]["shape"]) == shape, k
        ref = model.state_dict()[k].numpy()
        np.testing.assert_array_equal(tensors[k], ref.astype(np.float16 if fp16 else np.float32))
    if not fp16:
        back = load_model(path)
        for k, v in back.state_dict().items():
            if not k.endswith("num_batches_tracked"):
                assert torch.equal(v, model.state_dict()[k]), k


def test_cross_check_with_safetensors_package(tmp_path):
    st = pytest.importorskip("safetensors.numpy")
    model = random_model(tiny_config(), 2)
    path = str(tmp_path / "m.safetensors")
    export_model(model, path)
    theirs = st.load_file(path)
    ours, _ = safetensors_io.load_file(path)
    assert set(theirs) == set(ours)
    for k in ours:
        np.testing.assert_array_equal(theirs[k], ours[k])
    # And our reader reads their writer.
    st.save_file({"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.ones(3, dtype=np.float16)},
                 str(tmp_path / "t.safetensors"), metadata={"k": "v"})
    t, meta = safetensors_io.load_file(str(tmp_path / "t.safetensors"))
    assert meta == {"k": "v"} and t["a"].tolist() == [[0, 1, 2], [3, 4, 5]] and t["b"].dtype == np.float16


def test_reader_rejects_missing_and_misshaped(tmp_path):
    model = random_model(tiny_config(), 3)
    from ppdrone.export import metadata, model_tensors
    tensors = model_tensors(model)
    del tensors["head.dir.bias"]
    safetensors_io.save_file(str(tmp_path / "bad.safetensors"), tensors, metadata(model.cfg, False))
    with pytest.raises(ValueError, match="head.dir.bias"):
        load_model(str(tmp_path / "bad.safetensors"))
    tensors = model_tensors(model)
    tensors["up1.weight"] = tensors["up1.weight"][:, :, :1]
    safetensors_io.save_file(str(tmp_path / "bad2.safetensors"), tensors, metadata(model.cfg, False))
    with pytest.raises(ValueError, match="up1.weight"):
        load_model(str(tmp_path / "bad2.safetensors"))


def test_parity_dump(tmp_path):
    info = dump(str(tmp_path), tiny_config(), 2, 7)
    ref, meta = safetensors_io.load_file(str(tmp_path / "reference.safetensors"))
    assert meta["frames"] == "2"
    model = load_model(str(tmp_path / "model.safetensors"))
    cfg = model.cfg
    a = cfg.num_anchors_per_location()
    for i in range(2):
        pts = np.fromfile(str(tmp_path / f"frame{i}.bin"), dtype="<f4").reshape(-1, 4)
        np.testing.assert_array_equal(pts, ref[f"frame{i}.points"])
        m = ref[f"frame{i}.sites"].shape[0]
        assert m == info["sites"][i]
        assert ref[f"frame{i}.cls"].shape == (m, a) and ref[f"frame{i}.box"].shape == (m, 7 * a)
        assert ref[f"frame{i}.detections"].shape[1] == 10
        # The float32 model from the file reproduces the float64 reference within 1e-4.
        from ppdrone.pillars import pillarize
        pil = pillarize(pts, cfg)
        coords = torch.cat([torch.zeros(pil.num_pillars, 1, dtype=torch.long), torch.from_numpy(pil.coords).long()], 1)
        with torch.no_grad():
            out = model(torch.from_numpy(pil.features), torch.from_numpy(pil.num_points).long(), coords, 1)
        for k in ("cls", "box", "dir"):
            r = ref[f"frame{i}.{k}"]
            assert np.all(np.abs(out[k].numpy() - r) <= 1e-4 * np.maximum(np.abs(r), 1)), k
