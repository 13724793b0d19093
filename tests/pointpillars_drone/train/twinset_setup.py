"""Shared setup of the training tests that run on a fake twinset (test_train_tiny.py,
test_continue_amp.py): the fake twinset and the tiny config pointed at it.

Interpreter: as the tests (any python3 with torch >= 1.13 and numpy).
"""
from ppdrone.config import tiny_config
from ppdrone.twinset_fake import PRESETS, FakeSpec, write_fake_twinset


def make_fake_twinset(tmp_path_factory, seed: int) -> str:
    d = str(tmp_path_factory.mktemp("ts"))
    write_fake_twinset(d, FakeSpec(**vars(PRESETS["tiny"])), seed=seed)
    return d


def tiny_twinset_config(twinset: str, train_defaults: dict, **train):
    """The tiny config on `twinset` (intensities as the twin's 0..255), with the calling
    file's train defaults, then the call's overrides."""
    cfg = tiny_config()
    cfg.data.twinset = twinset
    cfg.pillars.intensity_scale = 1.0 / 255
    for k, v in {**train_defaults, **train}.items():
        setattr(cfg.train, k, v)
    return cfg.validate()
