"""The evaluation's splits, one table: each split's section title and the words that describe it.

Read by make_report.py (titles, descriptions, --split) and plot_frames.py (--split);
scripts/eval_model.sh checks EVAL_SPLIT against the same names before it calls either.
Each split has examples/digital_twin/scenarios/SPLIT/*.json and a dataset folder DATA/SPLIT.
"""

SPLITS = {
    "test": ("Test set", "held-out test scenarios the training never saw "),
    "val": ("Validation set", "validation scenarios (for choosing detector settings; not the test set) "),
    "unseen": ("Unseen set", "unseen scenarios: drone sizes the training never saw, other scenes and seeds "
                             "(a robustness check, run after the model was chosen; it chooses nothing) "),
}
