"""ppdrone: the PyTorch training reference of scatterconv's altitude-stratified PointPillars
drone detector (pillarizer, sparse-semantics network, anchors, losses, training, export).

Interpreter: any python3 with torch >= 1.13 and numpy (/usr/bin/python3 with Debian's
python3-torch 1.13 on the CPU; the GPU machine's python3 with torch 2.11). Docs:
docs/training.md (how to train) and docs/weights.md (the exported file, the exact rules the
C++ detector must follow).
"""
__version__ = "0.1.0"
