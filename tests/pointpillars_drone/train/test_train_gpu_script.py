"""scripts/device/train_gpu.sh on the CPU (--cpu, its smoke-test mode): a twinset given as a
gzipped tar, hard negatives mined with the init weights before training, the run given that
file, and the refusals of those options. The GPU machine's calls are scarce (a failed call
costs minutes of the session's device time), so the script's paths are checked here first.

Interpreter: as the tests (any python3 with torch >= 1.13 and numpy); the script is run with
PYTHON = this interpreter.
"""
import json
import os
import subprocess
import sys
import tarfile

import pytest

from ppdrone.export import export_model, random_model
from ppdrone.twinset_fake import PRESETS, FakeSpec, write_fake_twinset
from twinset_setup import tiny_twinset_config

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
SCRIPT = os.path.join(ROOT, "scripts", "device", "train_gpu.sh")


def run_script(args, out, timeout=240):
    env = dict(os.environ, PYTHON=sys.executable, OUT=str(out), OMP_NUM_THREADS="1")
    return subprocess.run(["bash", SCRIPT, "--cpu", "--workers", "0"] + args, cwd=ROOT, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    """A fake twinset packed as DIR.tgz holding one folder, and random tiny weights for it."""
    base = tmp_path_factory.mktemp("packed")
    ts = base / "fake_ts"
    write_fake_twinset(str(ts), FakeSpec(**vars(PRESETS["tiny"])), seed=3)
    tgz = base / "fake_ts.tgz"
    with tarfile.open(tgz, "w:gz") as t:
        t.add(ts, arcname="fake_ts")
    weights = str(base / "init_fp16.safetensors")
    export_model(random_model(tiny_twinset_config(str(ts), {}), seed=2), weights, fp16=True)
    return str(tgz), weights


def test_archive_and_mining_feed_the_run(packed, tmp_path):
    tgz, weights = packed
    run_dir = tmp_path / "work" / "run"
    out = tmp_path / "out"
    r = run_script(["--twinset", tgz, "--run-dir", str(run_dir), "--init-weights", weights,
                    "--mine-hard-negatives", "0.01", "--", "--tiny", "--epochs", "1",
                    "--hard-negative-share", "0.5"], out)
    assert r.returncode == 0, r.stdout[-3000:]
    unpacked = run_dir / "twinset" / "fake_ts"  # inside the run directory
    assert f"twinset archive {tgz} unpacked into {unpacked}" in r.stdout
    assert (unpacked / "backgrounds.safetensors").is_file()
    hn = json.load(open(run_dir / "hard_negatives.json"))
    assert hn["format"] == "ppdrone-hard-negatives-1" and hn["device"] == "cpu" and hn["complete"]
    assert hn["threshold"] == 0.01 and hn["weights"] == weights
    with_dets = sum(b["detections"] >= 1 for b in hn["backgrounds"])
    assert with_dets >= 1, hn["summary"]  # random weights at 0.01 fire: something to draw
    # The run trained with that file: its config and first log line name it.
    cfg = json.load(open(run_dir / "config.json"))
    assert cfg["data"]["hard_negatives"] == str(run_dir / "hard_negatives.json")
    assert cfg["data"]["hard_negative_share"] == 0.5
    summary = json.load(open(out / "train_summary.json"))
    assert summary["exit_status"] == 0 and summary["epochs_done"] == 1
    assert os.path.getsize(out / "model_last_fp16.safetensors") > 0
    # The progress lines of the scorer are kept out of the log; its summary line is in it.
    log = "\n".join(summary["stdout"])
    assert '"with_detections": %d' % with_dets in log
    assert " backgrounds, " not in log


@pytest.mark.parametrize("case", ["no_init", "not_tar", "two_folders", "missing"])
def test_refusals(case, packed, tmp_path):
    tgz, weights = packed
    args = ["--twinset", tgz, "--run-dir", str(tmp_path / "run"), "--init-weights", weights,
            "--mine-hard-negatives", "0.2"]
    want = {"no_init": "--mine-hard-negatives scores the backgrounds with the --init-weights model",
            "not_tar": "not a gzipped tar (tar xzf failed)",
            "two_folders": "must hold exactly one folder with backgrounds.safetensors",
            "missing": "not found (did the archive travel?"}[case]
    if case == "no_init":
        args = ["--twinset", tgz, "--mine-hard-negatives", "0.2"]
    elif case == "not_tar":
        bad = tmp_path / "bad.tgz"
        bad.write_bytes(b"not a tar file")
        args[1] = str(bad)
    elif case == "two_folders":
        two = tmp_path / "two.tgz"
        with tarfile.open(tgz) as src, tarfile.open(two, "w:gz") as dst:
            for m in src.getmembers():
                f = src.extractfile(m) if m.isfile() else None
                dst.addfile(m, f)
                m2 = tarfile.TarInfo(m.name.replace("fake_ts", "copy", 1))
                m2.size, m2.type, m2.mode = m.size, m.type, m.mode
                dst.addfile(m2, src.extractfile(m) if m.isfile() else None)
        args[1] = str(two)
    else:
        args[1] = str(tmp_path / "nowhere.tgz")
    r = run_script(args + ["--", "--tiny", "--epochs", "1"], tmp_path / "out", timeout=120)
    assert r.returncode == 2, r.stdout[-2000:]
    assert want in r.stdout, r.stdout[-2000:]
    assert not (tmp_path / "run" / "config.json").exists()  # nothing trained
