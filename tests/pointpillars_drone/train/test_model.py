"""Model-level properties: PFN max over real points only, head at the concat's sites, raster order.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import numpy as np
import torch

from ppdrone.config import tiny_config
from ppdrone.data_synthetic import SyntheticDroneDataset, collate
from ppdrone.export import random_model
from ppdrone.model import PointPillarsDrone
from ppdrone.sparse import sparse_conv_mask, transposed_conv_mask


def test_pfn_max_ignores_padding():
    cfg = tiny_config()
    model = random_model(cfg, 3)
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(5, 4, 9, generator=g)
    nums = torch.tensor([1, 2, 4, 3, 1])
    for p in range(5):
        feats[p, nums[p]:] = 0
    with torch.no_grad():
        base = model.pfn(feats, nums)
        padded = model.pfn(torch.cat([feats, torch.zeros(5, 6, 9)], dim=1), nums)
        # Reference: max over the real rows only.
        rows = []
        for p in range(5):
            y = model.pfn.linear(feats[p, : nums[p]])
            y = torch.relu(model.pfn.bn(y))
            rows.append(y.max(0).values)
    assert torch.allclose(base, padded, atol=0, rtol=0)
    assert torch.allclose(base, torch.stack(rows), atol=1e-6)
    # With BN's shift, a zero (padding) row would be positive: the choice matters.
    assert torch.relu(model.pfn.bn(model.pfn.linear(torch.zeros(1, 9)))).sum() > 0


def test_head_sites_are_the_union_of_upsampled_sites():
    cfg = tiny_config()
    cfg.synthetic.ground_points = 0
    cfg.synthetic.clutter_points = 3
    item = SyntheticDroneDataset(cfg, 1, seed=4)[0]
    batch = collate([item])
    model = random_model(cfg, 5)
    with torch.no_grad():
        out = model(batch["features"], batch["num_points"], batch["coords"], 1)
    nx, ny = cfg.grid_size()
    mask = torch.zeros(1, 1, ny, nx, dtype=torch.bool)
    c = batch["coords"]
    mask[c[:, 0], 0, c[:, 1], c[:, 2]] = True
    masks = []
    for s in cfg.backbone.layer_strides:
        mask = sparse_conv_mask(mask, 3, s, 1)
        masks.append(mask)
    union = None
    for m, s in zip(masks, cfg.backbone.upsample_strides):
        u = transposed_conv_mask(m, s, s)
        union = u if union is None else union | u
    expect = torch.nonzero(union[:, 0], as_tuple=False)
    assert torch.equal(out["sites"], expect)  # raster order (b, y, x)
    h, w = cfg.head_grid()
    assert out["sites"].shape[0] < h * w, "this frame should leave most of the grid inactive"
    a = cfg.num_anchors_per_location()
    assert out["cls"].shape == (expect.shape[0], a)
    assert out["box"].shape == (expect.shape[0], 7 * a) and out["dir"].shape == (expect.shape[0], 2 * a)


def test_batch_frames_are_independent():
    cfg = tiny_config()
    ds = SyntheticDroneDataset(cfg, 2, seed=1)
    items = [ds[0], ds[1]]
    model = random_model(cfg, 2)
    with torch.no_grad():
        both = model(**{k: collate(items)[k] for k in ("features", "num_points", "coords", "batch_size")})
        one = model(**{k: collate([items[1]])[k] for k in ("features", "num_points", "coords", "batch_size")})
    second = both["sites"][:, 0] == 1
    assert torch.equal(both["sites"][second][:, 1:], one["sites"][:, 1:])
    assert torch.allclose(both["cls"][second], one["cls"], atol=1e-5)
    assert isinstance(PointPillarsDrone, type) and np.isfinite(both["box"].numpy()).all()
