"""Data-parallel training: 2 gloo processes give the loss curve of one process with the same
global batch (same data order, same initial weights), with synchronized batch norm; per-rank
batch norm visibly does not; and a DDP run resumes exactly.

Interpreter: /usr/bin/python3 with Debian's python3-torch, or any python3 with torch >= 1.13.
Processes are started by ppdrone.launch (torchrun's environment; Debian's torchrun is broken
under Python 3.11), one torch thread each.
"""
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from ppdrone.train import load_checkpoint
from ppdrone.twinset_fake import PRESETS, FakeSpec, write_fake_twinset

PACKAGE = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..", "..", "examples",
                                        "pointpillars_drone", "train"))


def env():
    e = dict(os.environ, OMP_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1")
    e["PYTHONPATH"] = PACKAGE + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def kill_session(pid):
    """SIGKILL to the process group a start_new_session child leads (gone already: nothing to do)."""
    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def train(out, twinset, nproc, batch, *extra):
    args = ["--out", str(out), "--tiny", "--twinset", twinset, "--epochs", "2", "--frames", "8",
            "--batch-size", str(batch), "--device", "cpu", "--threads", "1", "--seed", "3"] + list(extra)
    launched = nproc > 1 or "--launch" in extra
    args = [a for a in args if a != "--launch"]
    if not launched:
        cmd = [sys.executable, "-m", "ppdrone.train"] + args
    else:
        # A run takes 3-8 s here. On a hang the launcher prints each rank's stack and stops them
        # (exit 124) well before the backstop below, which kills the whole session (launcher and
        # ranks: none may outlive the test).
        cmd = [sys.executable, "-m", "ppdrone.launch", "--nproc", str(max(1, nproc)), "--timeout", "90", "--"] + args
    p = subprocess.Popen(cmd, env=env(), cwd=PACKAGE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        text = p.communicate(timeout=120)[0].decode()
    except subprocess.TimeoutExpired:
        kill_session(p.pid)
        text = p.communicate()[0].decode()
        raise AssertionError("no exit within 120 s: " + " ".join(cmd) + "\n" + text[-6000:])
    finally:
        kill_session(p.pid)  # whatever it left behind
    assert p.returncode == 0, text[-6000:]
    return [json.loads(l) for l in open(os.path.join(str(out), "log.jsonl"))]


def rel(a, b):
    return abs(a - b) / max(abs(b), 1e-12)


@pytest.fixture(scope="module")
def twinset(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("ts"))
    write_fake_twinset(d, FakeSpec(**vars(PRESETS["tiny"])), seed=2)
    return d


def test_two_gloo_ranks_equal_one_process(tmp_path, twinset):
    # One launched rank (world size 1: DDP and the synced-BN formula) with the global batch 4.
    single = train(tmp_path / "single", twinset, 1, 4, "--launch")
    ddp = train(tmp_path / "ddp", twinset, 2, 2, "--sync-bn")
    assert len(single) == len(ddp) == 4
    for s, d in zip(single, ddp):
        assert s["positives"] == d["positives"] and s["active_sites"] == d["active_sites"]
        for k in ("loss", "cls_loss", "box_loss", "dir_loss", "grad_norm", "lr"):
            assert rel(d[k], s[k]) < 1e-5, (k, s, d)
    # A plain process (no torchrun: torch's native BatchNorm1d) gives the same losses; its
    # gradient norm differs by the native BN backward's rounding (measured up to 2e-4 relative,
    # the same between a plain and a launched single process).
    plain = train(tmp_path / "plain", twinset, 0, 4)
    for p, d in zip(plain, ddp):
        assert rel(d["loss"], p["loss"]) < 1e-5 and rel(d["grad_norm"], p["grad_norm"]) < 2e-3
    a = load_checkpoint(str(tmp_path / "single" / "checkpoint_last.pt"))["model"]
    b = load_checkpoint(str(tmp_path / "ddp" / "checkpoint_last.pt"))["model"]
    # Weights agree to a fraction of one step: Adam divides each gradient by its own running
    # magnitude, so summation-order noise (~1e-7 relative) on gradients near zero becomes a
    # visible part of one lr-sized step (lr <= 1e-3 here; measured differences <= 5e-6).
    for k in a:
        assert torch.allclose(a[k].double(), b[k].double(), rtol=1e-4, atol=2e-5), k
    ea = [json.loads(l) for l in open(str(tmp_path / "single" / "epochs.jsonl"))]
    eb = [json.loads(l) for l in open(str(tmp_path / "ddp" / "epochs.jsonl"))]
    assert [e["val"]["frames"] for e in ea] == [e["val"]["frames"] for e in eb]
    assert [(e["val"]["tp"], e["val"]["fp"], e["val"]["fn"]) for e in ea] == \
           [(e["val"]["tp"], e["val"]["fp"], e["val"]["fn"]) for e in eb]

    # Control: with per-rank BN statistics the curves part (so the comparison above can fail).
    local = train(tmp_path / "local_bn", twinset, 2, 2, "--no-sync-bn")
    assert max(rel(l["loss"], s["loss"]) for l, s in zip(local, single)) > 1e-4

    # Resume under DDP: stop after 3 iterations, go on, get the uninterrupted run's last loss.
    part = train(tmp_path / "resumed", twinset, 2, 2, "--sync-bn", "--max-iters", "3")
    assert len(part) == 3
    rest = train(tmp_path / "resumed", twinset, 2, 2, "--sync-bn", "--resume")
    assert len(rest) == 4 and rest[3]["iteration"] == 3
    assert rel(rest[3]["loss"], ddp[3]["loss"]) < 1e-6


HANGING_RANK = '''
import faulthandler, os, signal, sys, threading
faulthandler.register(signal.SIGUSR1, all_threads=True)
open(os.path.join(sys.argv[1], "rank%s.pid" % os.environ["RANK"]), "w").write(str(os.getpid()))
def wait_forever():
    threading.Event().wait()
wait_forever()
'''


def start_hanging_launch(tmp_path, timeout):
    (tmp_path / "hanging_rank.py").write_text(HANGING_RANK)
    e = env()
    e["PYTHONPATH"] = str(tmp_path) + os.pathsep + e["PYTHONPATH"]
    code = ("import sys; from ppdrone.launch import launch; "
            f"sys.exit(launch(2, [{str(tmp_path)!r}], module='hanging_rank', timeout_s={timeout!r}))")
    return subprocess.Popen([sys.executable, "-c", code], env=e, cwd=PACKAGE, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)


def pids_started(tmp_path, n=2, within_s=20.0):
    t0 = time.time()
    while time.time() - t0 < within_s:
        files = [tmp_path / f"rank{r}.pid" for r in range(n)]
        if all(f.exists() and f.read_text() for f in files):
            return [int(f.read_text()) for f in files]
        time.sleep(0.05)
    raise AssertionError("the ranks did not start")


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (dead, not yet reaped by its parent) counts as gone.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_launch_timeout_prints_each_ranks_stack_and_stops_them(tmp_path):
    p = start_hanging_launch(tmp_path, 3.0)
    pids = pids_started(tmp_path)
    try:
        out = p.communicate(timeout=30)[0].decode()
    finally:
        kill_session(p.pid)
    assert p.returncode == 124, out
    assert "ran past --timeout 3 s" in out
    assert out.count("in wait_forever") == 2, out  # one stack per rank, naming the function it waits in
    for rank, pid in enumerate(pids):  # each under its own header, whole (not interleaved)
        head = out.index(f"ppdrone.launch: rank {rank} (pid {pid}):")
        nxt = out.find("ppdrone.launch: rank", head + 1)
        assert "in wait_forever" in (out[head:] if nxt < 0 else out[head:nxt]), out
    time.sleep(0.5)
    assert not any(alive(pid) for pid in pids)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_launch_killed_by_sigkill_leaves_no_rank_behind(tmp_path):
    p = start_hanging_launch(tmp_path, None)
    pids = pids_started(tmp_path)
    assert all(alive(pid) for pid in pids)
    p.kill()  # the launcher alone, with no chance to clean up
    p.wait()
    t0 = time.time()
    while any(alive(pid) for pid in pids) and time.time() - t0 < 10:
        time.sleep(0.05)
    left = [pid for pid in pids if alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, "ranks outlived a SIGKILLed launcher"
