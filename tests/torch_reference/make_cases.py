#!/usr/bin/env python3
"""Writes PyTorch reference cases for the scatter operators.

Interpreter: any python3 with torch >= 1.13 (CI uses /usr/bin/python3 with Debian's
python3-torch). Usage: make_cases.py OUT_FILE [SEED]

Without SEED the seed is SCATTERCONV_TEST_SEED, or else fresh; it is printed either way.

For random sparse inputs, the dense PyTorch layers (Conv2d / ConvTranspose2d semantics via
torch.nn.functional, float64) are run on the densified input with weights in PyTorch's own
layouts (OIHW, IOHW). The C++ test (test_torch_reference.cpp) converts the weights, runs the
scatter operators and compares at the output sites; everywhere else the dense output must be
the bias alone, which pins the output site sets independently of our own reference.

Text format, one case after another:
  case <op> B H W Cin Cout kh kw sh sw ph pw dh dw has_bias
  sites N, then N lines: b y x f_0 .. f_{Cin-1}
  weight <count>, values in PyTorch's layout, one line
  bias <count>, values, one line
  output B Ho Wo Cout, then B*Ho*Wo lines of Cout values (NHWC order)
"""
import os
import random
import sys

import torch
import torch.nn.functional as F


def fmt(values):
    return " ".join(repr(float(v)) for v in values)


def main(out_path, seed):
    rng = random.Random(seed)
    torch.manual_seed(seed)
    cases = []
    while len(cases) < 60:
        op = ["sparse", "submanifold", "transposed"][len(cases) % 3]
        b, h, w = rng.randint(1, 2), rng.randint(1, 20), rng.randint(1, 20)
        cin, cout = rng.randint(1, 8), rng.randint(1, 8)
        k = [rng.randint(1, 5), rng.randint(1, 5)]
        s = [rng.randint(1, 3), rng.randint(1, 3)]
        d = [rng.randint(1, 2), rng.randint(1, 2)]
        p = [rng.randint(0, 2), rng.randint(0, 2)]
        if op == "submanifold":
            k = [2 * rng.randint(0, 2) + 1 for _ in range(2)]
            s = [1, 1]
            p = [d[i] * (k[i] - 1) // 2 for i in range(2)]
        if op == "transposed":
            ho = (h - 1) * s[0] - 2 * p[0] + d[0] * (k[0] - 1) + 1
            wo = (w - 1) * s[1] - 2 * p[1] + d[1] * (k[1] - 1) + 1
        else:
            ho = (h + 2 * p[0] - d[0] * (k[0] - 1) - 1) // s[0] + 1
            wo = (w + 2 * p[1] - d[1] * (k[1] - 1) - 1) // s[1] + 1
        if ho <= 0 or wo <= 0:
            continue
        density = rng.choice([0.0, 0.05, 0.3, 1.0])
        mask = (torch.rand(b, h, w) < density) if density < 1.0 else torch.ones(b, h, w, dtype=torch.bool)
        x = torch.randn(b, cin, h, w, dtype=torch.float64) * mask.unsqueeze(1)
        has_bias = rng.random() < 0.75
        bias = torch.randn(cout, dtype=torch.float64) if has_bias else torch.zeros(cout, dtype=torch.float64)
        if op == "transposed":
            weight = torch.randn(cin, cout, k[0], k[1], dtype=torch.float64)  # IOHW
            y = F.conv_transpose2d(x, weight, bias, stride=s, padding=p, dilation=d)
        else:
            weight = torch.randn(cout, cin, k[0], k[1], dtype=torch.float64)  # OIHW
            y = F.conv2d(x, weight, bias, stride=s, padding=p, dilation=d)
        assert y.shape == (b, cout, ho, wo)
        lines = [f"case {op} {b} {h} {w} {cin} {cout} {k[0]} {k[1]} {s[0]} {s[1]} {p[0]} {p[1]} {d[0]} {d[1]} {int(has_bias)}"]
        sites = mask.nonzero().tolist()  # raster order (b, y, x)
        lines.append(f"sites {len(sites)}")
        for (bb, yy, xx) in sites:
            lines.append(f"{bb} {yy} {xx} " + fmt(x[bb, :, yy, xx]))
        lines.append(f"weight {weight.numel()}")
        lines.append(fmt(weight.flatten()))
        lines.append(f"bias {cout}")
        lines.append(fmt(bias))
        lines.append(f"output {b} {ho} {wo} {cout}")
        for row in y.permute(0, 2, 3, 1).reshape(-1, cout):
            lines.append(fmt(row))
        cases.append("\n".join(lines))
    with open(out_path, "w") as f:
        f.write("\n".join(cases) + "\n")


if __name__ == "__main__":
    if len(sys.argv) > 2:
        seed = int(sys.argv[2])
    else:
        seed = int(os.environ.get("SCATTERCONV_TEST_SEED", random.SystemRandom().randrange(2**31)))
    print(f"torch reference cases seed: {seed}  (replay: SCATTERCONV_TEST_SEED={seed})")
    main(sys.argv[1], seed)
