"""pytest setup for the training reference's tests.

Interpreter: /usr/bin/python3 with Debian's python3-torch (CI), or any python3 with
torch >= 1.13 and numpy. Run: /usr/bin/python3 -m pytest tests/pointpillars_drone/train -q
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
PACKAGE_ROOT = os.path.normpath(os.path.join(HERE, "..", "..", "..", "examples", "pointpillars_drone", "train"))
if PACKAGE_ROOT not in sys.path:
    sys.path.insert(0, PACKAGE_ROOT)

# torch's own default thread count is left alone: forcing more threads than the CPU quota
# allows made the tiny training run 15 times slower on the 2-core CI machine.
