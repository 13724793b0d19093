"""Sparse emulation against a naive reference: dense loops in double.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
"""
import itertools

import torch

from ppdrone.sparse import MaskedConvBN, sparse_conv_mask, transposed_conv_mask


def random_sparse(b, c, h, w, density, seed):
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand(b, 1, h, w, generator=g) < density
    x = torch.randn(b, c, h, w, generator=g, dtype=torch.float64) * mask
    return x, mask


def set_bn(layer, seed):
    g = torch.Generator().manual_seed(seed)
    c = layer.bn.num_features
    with torch.no_grad():
        layer.bn.weight.copy_(0.5 + torch.rand(c, generator=g, dtype=torch.float64))
        layer.bn.bias.copy_(torch.randn(c, generator=g, dtype=torch.float64))
        layer.bn.running_mean.copy_(torch.randn(c, generator=g, dtype=torch.float64))
        layer.bn.running_var.copy_(0.5 + torch.rand(c, generator=g, dtype=torch.float64))
    layer.eval()


def bn_relu(v, bn):
    y = (v - bn.running_mean) / torch.sqrt(bn.running_var + bn.eps) * bn.weight + bn.bias
    return torch.clamp(y, min=0)


def naive_forward(x, mask, weight, kind, k, s, p):
    """Scatter form, one input site at a time: returns (sums dict site -> vector, site set)."""
    b, cin, h, w = x.shape
    if kind == "transposed":
        ho, wo = (h - 1) * s - 2 * p + k, (w - 1) * s - 2 * p + k
    else:
        ho, wo = (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1
    cout = weight.shape[1] if kind == "transposed" else weight.shape[0]
    sums = {}
    for bi, i, j in itertools.product(range(b), range(h), range(w)):
        if not mask[bi, 0, i, j]:
            continue
        for m, n in itertools.product(range(k), range(k)):
            if kind == "transposed":
                oy, ox = i * s - p + m, j * s - p + n
                wt = weight[:, :, m, n]  # (cin, cout)
            else:
                ny, nx = i + p - m, j + p - n
                if ny % s or nx % s:
                    continue
                oy, ox = ny // s, nx // s
                wt = weight[:, :, m, n].t()
            if not (0 <= oy < ho and 0 <= ox < wo):
                continue
            key = (bi, oy, ox)
            sums.setdefault(key, torch.zeros(cout, dtype=torch.float64))
            sums[key] = sums[key] + x[bi, :, i, j] @ wt
    return sums, (b, cout, ho, wo)


def check(kind, k, s, p, shape=(2, 3, 9, 11), density=0.2, seed=0):
    x, mask = random_sparse(shape[0], shape[1], shape[2], shape[3], density, seed)
    layer = MaskedConvBN(kind, shape[1], 4, k, s, p, 1e-3, 0.01).double()
    set_bn(layer, seed + 1)
    with torch.no_grad():
        y, ymask = layer(x, mask)
    sums, out_shape = naive_forward(x, mask, layer.weight.detach(), kind, k, s, p)
    assert tuple(y.shape) == out_shape
    if kind == "submanifold":
        sites = {(bi, i, j) for bi, i, j in itertools.product(range(shape[0]), range(shape[2]), range(shape[3]))
                 if mask[bi, 0, i, j]}
    else:
        sites = set(sums)
    expect = torch.zeros(out_shape, dtype=torch.float64)
    expect_mask = torch.zeros(out_shape[0], 1, out_shape[2], out_shape[3], dtype=torch.bool)
    for key in sites:
        v = sums.get(key, torch.zeros(out_shape[1], dtype=torch.float64))
        expect[key[0], :, key[1], key[2]] = bn_relu(v, layer.bn)
        expect_mask[key[0], 0, key[1], key[2]] = True
    assert torch.equal(ymask, expect_mask), f"{kind}: site sets differ"
    assert torch.allclose(y, expect, rtol=1e-12, atol=1e-12)
    assert torch.all(y[~ymask.expand_as(y)] == 0), "inactive sites must be exactly zero"
    return ymask


def test_submanifold_is_conv_then_mask():
    ymask = check("submanifold", 3, 1, 1)
    assert ymask.sum() > 0


def test_sparse_conv_stride2_dilates_sites():
    x, mask = random_sparse(2, 3, 9, 11, 0.2, 0)
    ymask = check("sparse", 3, 2, 1)
    assert ymask.sum() > 0
    # The site set is the ones-kernel conv of the mask: every output reached by an input.
    assert torch.equal(ymask, sparse_conv_mask(mask, 3, 2, 1))


def test_sparse_conv_stride1():
    check("sparse", 3, 1, 1, seed=3)


def test_transposed_sites_and_values():
    for k in (1, 2, 4):
        check("transposed", k, k, 0, shape=(1, 3, 5, 4), density=0.3, seed=k)
    x, mask = random_sparse(1, 1, 5, 4, 0.3, 2)
    m = transposed_conv_mask(mask, 2, 2)
    assert torch.equal(m, mask.repeat_interleave(2, dim=2).repeat_interleave(2, dim=3))


def test_bn_training_statistics_over_active_sites_only():
    x, mask = random_sparse(2, 3, 12, 12, 0.15, 5)
    layer = MaskedConvBN("submanifold", 3, 4, 3, 1, 1, 1e-5, 0.1).double()
    layer.train()
    y, ymask = layer(x, mask)
    raw = torch.nn.functional.conv2d(x, layer.weight, padding=1)
    rows = raw.permute(0, 2, 3, 1)[mask[:, 0]]  # active sites only
    mean = rows.mean(0)
    assert torch.allclose(layer.bn.running_mean, 0.1 * mean, atol=1e-12)
    var_unbiased = rows.var(0, unbiased=True)
    assert torch.allclose(layer.bn.running_var, 0.9 + 0.1 * var_unbiased, atol=1e-12)
    norm = (rows - mean) / torch.sqrt(rows.var(0, unbiased=False) + 1e-5) * layer.bn.weight + layer.bn.bias
    assert torch.allclose(y.permute(0, 2, 3, 1)[mask[:, 0]], torch.clamp(norm, min=0), atol=1e-10)
    assert torch.all(y[~ymask.expand_as(y)] == 0)
