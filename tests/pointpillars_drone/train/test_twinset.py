"""The twinset reader and frame composer against independent references.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.

Every check runs on a fake twinset written by ppdrone.twinset_fake and, when there is one, on
the digital twin's own output: $PPDRONE_TWINSET or data/twinset/ (docs/training.md).
"""
import json
import math
import os
import shutil

import numpy as np
import pytest
import torch

from ppdrone import safetensors_io
from ppdrone.config import tiny_config
from ppdrone.twinset import Twinset, TwinsetDataset, TwinsetError, TwinsetFrames
from ppdrone.twinset_fake import PRESETS, FakeSpec, write_fake_twinset

REPO = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
# The digital twin's output (drone-twin twinset), when present: $PPDRONE_TWINSET, else data/twinset.
REAL_TWINSET = os.environ.get("PPDRONE_TWINSET") or os.path.join(REPO, "data", "twinset")


@pytest.fixture(scope="module")
def fake_dir(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("twinset"))
    write_fake_twinset(d, FakeSpec(**vars(PRESETS["tiny"])), seed=3)
    return d


def twinset_dirs():
    out = ["fake"]
    if os.path.isfile(os.path.join(REAL_TWINSET, "backgrounds.safetensors")):
        out.append(REAL_TWINSET)
    return out


@pytest.fixture(params=twinset_dirs())
def ts(request, fake_dir):
    return Twinset(fake_dir if request.param == "fake" else request.param)


def reference_compose(ts, b, chosen):
    """Per ray, in plain Python: every candidate return (background first, then the instances in
    order), the nearest wins, the earlier on a tie."""
    ph = int(ts.bg_phase[b])
    cand = {}
    for r in range(ts.rays):
        cm = int(ts.range_cm[b, r])
        if cm:
            cand[r] = [(cm / 100.0, -1, int(ts.bg_intensity[b, r]))]
    for g, i in enumerate(chosen):
        for m in range(int(ts.offsets[i]), int(ts.offsets[i + 1])):
            cand.setdefault(int(ts.ray[m]), []).append((float(ts.range_m[m]), g, int(ts.inst_intensity[m])))
    pts, owners = [], []
    for r in sorted(cand):
        best = cand[r][0]
        for c in cand[r][1:]:
            if c[0] < best[0]:
                best = c
        d = [float(v) for v in ts.dirs[ph, r]]
        pts.append([d[0] * best[0], d[1] * best[0], d[2] * best[0], best[2]])
        owners.append(best[1])
    return np.asarray(pts, dtype=np.float64).reshape(-1, 4), np.asarray(owners)


def test_fake_files_follow_the_contract(fake_dir):
    bg, bmeta = safetensors_io.load_file(os.path.join(fake_dir, "backgrounds.safetensors"))
    inst, imeta = safetensors_io.load_file(os.path.join(fake_dir, "instances.safetensors"))
    assert bg["range_cm"].dtype == np.uint16 and bg["intensity"].dtype == np.uint8
    assert bg["dirs"].dtype == np.float32 and bg["phase"].dtype == np.int32
    assert inst["offsets"].dtype == np.int64 and inst["ray"].dtype == np.int32
    assert bmeta["format"] == imeta["format"] == "twinset-1"
    assert len(json.loads(bmeta["scenes"])) == bg["range_cm"].shape[0]
    assert {"generator", "seed", "sensor"} <= set(bmeta)
    # Instances keep only the twin's >= 10-hit clusters, and their rays are distinct.
    n = np.diff(inst["offsets"])
    assert n.min() >= 10
    for i in range(len(n)):
        r = inst["ray"][inst["offsets"][i]:inst["offsets"][i + 1]]
        assert len(np.unique(r)) == len(r)


def test_u16_round_trip(tmp_path):
    a = np.array([[0, 1, 65535], [300, 2, 7]], dtype=np.uint16)
    p = str(tmp_path / "u16.safetensors")
    safetensors_io.save_file(p, {"a": a, "b": np.arange(3, dtype=np.uint8)})
    t, _ = safetensors_io.load_file(p)
    assert t["a"].dtype == np.dtype("<u2") and np.array_equal(t["a"], a)


def test_composition_matches_the_per_ray_reference(ts):
    cfg = tiny_config()
    frames = TwinsetFrames(ts, cfg.data, "all", seed=5)
    checked = occluded = 0
    for index in range(min(len(frames), 12)):
        f = frames.frame(index)
        pts, owners = reference_compose(ts, f.background, list(f.instance))
        assert f.points.shape == pts.shape
        assert np.allclose(f.points.astype(np.float64), pts, rtol=0, atol=1e-4)  # float32 of the same product
        assert np.array_equal(f.point_owner, owners)
        for g in range(len(f.instance)):
            assert f.num_points[g] == int((owners == g).sum())
            occluded += int(f.num_points[g] < ts.returns[f.instance[g]])
        checked += len(f.instance)
    assert checked > 0


def test_occlusion_hand_case(fake_dir, tmp_path):
    """Two instances on the same rays: the nearer keeps them; a ray where the background is
    nearer keeps the background; a ray where only the farther instance returns keeps it."""
    ts = Twinset(fake_dir)
    d = str(tmp_path / "hand")
    shutil.copytree(fake_dir, d)
    bg, bmeta = safetensors_io.load_file(os.path.join(d, "backgrounds.safetensors"))
    b = 0
    ph = int(bg["phase"][b])
    bg["range_cm"][b, :] = 0
    bg["range_cm"][b, 10] = 500  # 5 m background on ray 10
    bg["range_cm"][b, 20] = 5000  # 50 m background on ray 20
    safetensors_io.save_file(os.path.join(d, "backgrounds.safetensors"), bg, bmeta)
    inst = {"offsets": np.array([0, 3, 6], np.int64), "ray": np.array([10, 20, 30, 20, 30, 40], np.int32),
            "range_m": np.array([8.0, 8.0, 8.0, 7.0, 9.0, 9.0], np.float32),
            "intensity": np.array([1, 2, 3, 4, 5, 6], np.uint8), "phase": np.array([ph, ph], np.int32),
            "box": np.array([[8, 0, 0, 1.6, 1.6, 1, 0], [7, 3, 0, 1.6, 1.6, 1, 0]], np.float32),
            "tight": np.ones((2, 3), np.float32)}
    safetensors_io.save_file(os.path.join(d, "instances.safetensors"), inst, {"format": "twinset-1"})
    t2 = Twinset(d)
    f = t2.compose(b, [0, 1])
    by_ray = {}
    for p, o in zip(f.points, f.point_owner):
        r = float(np.linalg.norm(p[:3]))
        by_ray[round(r, 3)] = (o, p[3])
    # ray 10: bg 5 m beats inst0 8 m; ray 20: inst1 7 m beats inst0 8 m and bg 50 m;
    # ray 30: inst0 8 m beats inst1 9 m; ray 40: inst1 alone.
    assert f.points.shape[0] == 4
    assert sorted(f.point_owner.tolist()) == [-1, 0, 1, 1]
    assert f.num_points.tolist() == [1, 2]
    assert by_ray[5.0][0] == -1 and by_ray[7.0] == (1, 4) and by_ray[8.0] == (0, 3) and by_ray[9.0] == (1, 6)


def test_determinism_epochs_and_modes(ts):
    cfg = tiny_config()
    a = TwinsetFrames(ts, cfg.data, "train", seed=9)
    b = TwinsetFrames(ts, cfg.data, "train", seed=9)
    for i in (0, 3, len(a) - 1):
        fa, fb = a.frame(i, epoch=2), b.frame(i, epoch=2)
        assert np.array_equal(fa.points, fb.points) and np.array_equal(fa.instance, fb.instance)
    # Twin mode re-composes every epoch; scenes mode and validation never do.
    diff = sum(not np.array_equal(a.frame(i, 0).instance, a.frame(i, 1).instance) for i in range(len(a)))
    assert diff > 0
    s = TwinsetFrames(ts, cfg.data, "train", seed=9, mode="scenes")
    v = TwinsetFrames(ts, cfg.data, "val", seed=9)
    for i in range(min(len(s), 6)):
        assert np.array_equal(s.frame(i, 0).points, s.frame(i, 5).points)
    for i in range(min(len(v), 6)):
        assert np.array_equal(v.frame(i, 0).points, v.frame(i, 3).points)


def test_plan_rules(ts):
    cfg = tiny_config()
    frames = TwinsetFrames(ts, cfg.data, "train", seed=1, num_frames=200)
    counts = []
    for i in range(len(frames)):
        f = frames.frame(i)
        n = len(f.instance)
        counts.append(n)
        assert n <= cfg.data.drones_per_frame[1]
        assert all(int(ts.inst_phase[j]) == f.phase == int(ts.bg_phase[f.background]) for j in f.instance)
        assert set(f.instance.tolist()) <= set(frames.instances.tolist())
        assert all(ts.returns[j] >= cfg.data.instance_min_returns for j in f.instance)
        if ts.sensor_height is not None:  # never under the background's ground
            assert all(ts.box[j, 2] - ts.box[j, 5] / 2 > -ts.sensor_height[f.background] for j in f.instance)
        for x in range(n):
            for y in range(x + 1, n):
                bx, by = ts.box[f.instance[x]], ts.box[f.instance[y]]
                # the label boxes' circumscribed circles or z spans are apart: no overlap
                far = math.hypot(bx[0] - by[0], bx[1] - by[1]) >= 0.5 * (math.hypot(bx[3], bx[4]) + math.hypot(by[3], by[4]))
                assert far or abs(bx[2] - by[2]) >= 0.5 * (bx[5] + by[5])
    counts = np.asarray(counts)
    assert (counts == 0).any() and (counts >= 2).any()


def test_split_by_scene_and_instances(ts):
    scenes = np.asarray(ts.scenes)
    whole = ts.split(0.2, split_by="scene")
    tb, vb = set(whole["train"]["backgrounds"].tolist()), set(whole["val"]["backgrounds"].tolist())
    assert tb and vb and not (tb & vb) and len(tb | vb) == ts.num_backgrounds
    if len(set(ts.scenes)) >= 2:
        assert not set(scenes[list(tb)]) & set(scenes[list(vb)])
    sp = ts.split(0.2)  # sequence: the tail of every scene name
    tb, vb = set(sp["train"]["backgrounds"].tolist()), set(sp["val"]["backgrounds"].tolist())
    assert tb and vb and not (tb & vb) and len(tb | vb) == ts.num_backgrounds
    for name in set(ts.scenes):
        idx = np.nonzero(scenes == name)[0]
        k = min(len(idx) - 1, max(1, int(round(0.2 * len(idx)))))
        assert set(idx[len(idx) - k:].tolist()) <= vb and set(idx[:len(idx) - k].tolist()) <= tb
    ti, vi = set(sp["train"]["instances"].tolist()), set(sp["val"]["instances"].tolist())
    assert not (ti & vi) and len(ti | vi) == ts.num_instances
    for k in np.unique(ts.inst_phase):
        have = set(np.nonzero(ts.inst_phase == k)[0].tolist())
        assert have & ti and (len(have) < 5 or have & vi)
    with pytest.raises(TwinsetError, match="val_scenes"):
        ts.split(0.2, ["no_such_scene"])


def test_single_scene_splits_the_sequence_tail(fake_dir, tmp_path):
    d = str(tmp_path / "one")
    shutil.copytree(fake_dir, d)
    bg, meta = safetensors_io.load_file(os.path.join(d, "backgrounds.safetensors"))
    meta["scenes"] = json.dumps(["only"] * bg["range_cm"].shape[0])
    safetensors_io.save_file(os.path.join(d, "backgrounds.safetensors"), bg, meta)
    b = bg["range_cm"].shape[0]
    k = int(round(0.25 * b))
    for by in ("sequence", "scene"):
        sp = Twinset(d).split(0.25, split_by=by)
        assert sp["val"]["backgrounds"].tolist() == list(range(b - k, b))


def test_euclidean_mode_moves_rigid_clusters(ts):
    cfg = tiny_config()
    twin = TwinsetFrames(ts, cfg.data, "train", seed=4)
    euc = TwinsetFrames(ts, cfg.data, "train", seed=4, mode="euclidean")
    seen = 0
    for i in range(min(len(twin), 10)):
        ft, fe = twin.frame(i, 1), euc.frame(i, 1)
        # Same background and the same insertion boxes as the twin composition.
        assert ft.background == fe.background and np.array_equal(ft.instance, fe.instance)
        assert np.array_equal(fe.boxes, ft.boxes)
        bg_n = int((ts.range_cm[fe.background] > 0).sum())
        assert int((fe.point_owner == -1).sum()) == bg_n  # no background point is occluded
        for g, (t, s) in enumerate(zip(fe.instance, fe.source)):
            assert s in set(euc.pool.tolist())
            src = ts.instance_points(int(s)).astype(np.float64)
            got = fe.points[fe.point_owner == g].astype(np.float64)
            assert got.shape == src.shape and fe.num_points[g] == src.shape[0]
            # Rigid: the offsets from the box centre keep their lengths and z, and turn by the yaw difference.
            a = float(ts.box[t, 6]) - float(ts.box[s, 6])
            ls, lg = src[:, :3] - ts.box[s, :3], got[:, :3] - ts.box[t, :3]
            rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            assert np.allclose(lg[:, :2], ls[:, :2] @ rot.T, atol=1e-3) and np.allclose(lg[:, 2], ls[:, 2], atol=1e-3)
            assert np.array_equal(got[:, 3], src[:, 3])
            seen += 1
    assert seen > 0


def test_dataset_targets_ignore_hard_drones(ts):
    from ppdrone.config import default_config
    # The fake set fits the tiny config's range, the twin's the default one's.
    cfg = tiny_config() if "fake" in ts.meta_instances.get("mesh", "") else default_config()
    cfg.data.min_points = 10
    cfg.data.instance_min_returns = 0  # insert sparse instances too: they are the hard cases
    ds = TwinsetDataset(cfg, ts, "train", num_frames=200, seed=2)
    hard_frames = 0
    for i in range(len(ds)):
        if hard_frames >= 3:
            break
        f = ds.frames.frame(i)
        hard = f.num_points < 10
        if not hard.any():
            continue
        item = ds[i]
        t = item["targets"]
        assert t.stats["gt"] == int((~hard).sum()) and t.stats["hard_boxes"] == int(hard.sum())
        # The same frame with the hard drones as plain GTs would give them positives; as ignore
        # boxes those anchors are ignored (-1), never negatives.
        as_gt = ds.assigner.assign(torch.from_numpy(f.boxes))
        own = set(t.pos_index.tolist())
        extra = [k for k in as_gt.pos_index.tolist() if k not in own]
        if extra:
            assert all(int(t.labels[k]) == -1 for k in extra)
            hard_frames += 1
    assert hard_frames > 0


def test_no_intensity_zeroes_the_feature(ts):
    cfg = tiny_config()
    cfg.pillars.intensity_scale = 1.0 / 255
    on = TwinsetDataset(cfg, ts, "train", num_frames=2, seed=0)[0]["pillars"]
    cfg.pillars.use_intensity = False
    off = TwinsetDataset(cfg, ts, "train", num_frames=2, seed=0)[0]["pillars"]
    assert np.abs(on.features[..., 3]).max() > 0.05 and np.abs(on.features[..., 3]).max() <= 1.0
    assert np.all(off.features[..., 3] == 0)
    assert np.array_equal(np.delete(on.features, 3, axis=2), np.delete(off.features, 3, axis=2))


@pytest.mark.parametrize("case", ["missing", "dtype", "ray", "offsets", "format", "scenes", "phase"])
def test_bad_twinsets_are_named_errors(fake_dir, tmp_path, case):
    d = str(tmp_path / case)
    shutil.copytree(fake_dir, d)
    bp, ip = os.path.join(d, "backgrounds.safetensors"), os.path.join(d, "instances.safetensors")
    bg, bmeta = safetensors_io.load_file(bp)
    inst, imeta = safetensors_io.load_file(ip)
    expect = {"missing": "'tight' is missing", "dtype": "'range_cm'", "ray": "ray indices", "offsets": "offsets",
              "format": "format", "scenes": "scenes", "phase": "phase"}[case]
    if case == "missing":
        del inst["tight"]
    elif case == "dtype":
        bg["range_cm"] = bg["range_cm"].astype(np.int32)
    elif case == "ray":
        inst["ray"][5] = bg["dirs"].shape[1]
    elif case == "offsets":
        inst["offsets"][-1] += 1
    elif case == "format":
        imeta["format"] = "twinset-0"
    elif case == "scenes":
        bmeta["scenes"] = json.dumps(["a"])
    elif case == "phase":
        inst["phase"][0] = bg["dirs"].shape[0]
    safetensors_io.save_file(bp, bg, bmeta)
    safetensors_io.save_file(ip, inst, imeta)
    with pytest.raises(TwinsetError, match=expect) as e:
        Twinset(d)
    assert ("instances" in str(e.value)) or ("backgrounds" in str(e.value))


@pytest.mark.parametrize("balance", [0.0, 0.5, 1.0])
def test_layer_balance_draw_probabilities(ts, balance):
    """The first instance a plan draws (count 1 takes it whatever it overlaps) follows
    (1 - b) / n + b / (L * n_layer): checked per layer against that formula over 4,000 seeded draws
    (4 sigma of the binomial), so b = 1 gives every present layer the same share."""
    seed = int(np.random.SeedSequence().entropy % (2 ** 31))
    print(f"seed {seed}")
    rng = np.random.default_rng(seed)
    cand = np.nonzero(ts.returns >= 1)[0]
    b = 0
    eligible = cand[ts.inst_phase[cand] == ts.bg_phase[b]]
    if ts.sensor_height is not None:
        eligible = eligible[ts.box[eligible, 2] - 0.5 * ts.box[eligible, 5] > -ts.sensor_height[b]]
    layers = ts.instance_layers()
    lay = layers[eligible]
    present, per = np.unique(lay, return_counts=True)
    if present.size < 2:
        pytest.skip(f"background {b}'s phase has instances in {present.size} layer(s) only")
    expect = {int(l): (1 - balance) * n / eligible.size + balance / present.size for l, n in zip(present, per)}
    draws = 4000
    got = np.zeros(int(layers.max()) + 1)
    for _ in range(draws):
        first = ts.plan(rng, b, cand, 1, layer_balance=balance)
        got[layers[first[0]]] += 1
    for l, p in expect.items():
        sigma = math.sqrt(draws * p * (1 - p))
        assert abs(got[l] - draws * p) <= 4 * sigma + 1, (l, got[l], draws * p)
    assert got.sum() == draws

