#!/usr/bin/env python3
"""A minimal single-node stand-in for torchrun: starts N processes of `ppdrone.train` with
torchrun's environment (MASTER_ADDR, MASTER_PORT, WORLD_SIZE, RANK, LOCAL_RANK).

Interpreter: any python3 with torch >= 1.13. Why it exists: Debian's torch 1.13 torchrun
(`python3 -m torch.distributed.run`) fails under Python 3.11 before starting any worker
(AttributeError in its elastic agent), so the CPU tests and CPU users launch with this; on
the GPU machine torchrun works as well (docs/training.md).

  python3 -m ppdrone.launch --nproc 2 -- --out runs/ddp --tiny --device cpu --threads 1

If a process fails, the others are terminated and the exit status is the first failure's.
The ranks never outlive the launcher: SIGTERM / SIGINT to it terminate them, and on Linux each
rank is also told by the kernel (PR_SET_PDEATHSIG) when the launcher dies, even by SIGKILL.
SIGUSR1 to the launcher is passed on, one rank at a time under a header line: each rank prints
every thread's Python stack to stderr (ppdrone.train registers faulthandler for it) and goes on. `--timeout S` does that by itself
when the ranks run longer than S seconds, then terminates them (exit status 124): a hang
reports where each rank waits instead of blocking its caller.
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from typing import List, Optional

TIMED_OUT = 124  # the exit status of coreutils' timeout


class _Terminated(Exception):
    """SIGTERM reached the launcher: stop the ranks, then exit."""


try:
    import ctypes
    _LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None
except (ImportError, OSError):
    _LIBC = None


def _die_with_parent() -> None:
    # Runs in each rank between fork and exec (nothing imported here): the kernel sends SIGTERM
    # to the rank when the launcher exits, however it exits, even by SIGKILL.
    _LIBC.prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG = 1


def _stop(procs, grace_s: float = 5.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()  # our own children only
    deadline = time.time() + grace_s
    for p in procs:
        try:
            p.wait(max(0.0, deadline - time.time()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def launch(nproc: int, train_args: List[str], module: str = "ppdrone.train", env=None, cwd=None,
           timeout_s: Optional[float] = None) -> int:
    if nproc < 1:
        raise ValueError("--nproc must be >= 1")
    if timeout_s is not None and timeout_s <= 0:
        raise ValueError("--timeout must be > 0 seconds")
    base = dict(os.environ if env is None else env)
    base.update({"MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(free_port()), "WORLD_SIZE": str(nproc)})
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base["PYTHONPATH"] = here + (os.pathsep + base["PYTHONPATH"] if base.get("PYTHONPATH") else "")
    procs = []

    def on_term(signum, frame):
        raise _Terminated()

    def on_usr1(signum, frame):
        # One rank at a time, each under a header: faulthandler writes a stack at once, and two
        # ranks writing into the same pipe together interleave their lines (seen in CI).
        for rank, p in enumerate(procs):
            if p.poll() is None:
                print(f"ppdrone.launch: rank {rank} (pid {p.pid}):", file=sys.stderr, flush=True)
                p.send_signal(signal.SIGUSR1)
                time.sleep(0.5)

    saved = {}
    if hasattr(signal, "SIGUSR1"):
        try:
            saved[signal.SIGTERM] = signal.signal(signal.SIGTERM, on_term)
            saved[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, on_usr1)
        except ValueError:  # not the main thread: no handlers; on Linux the ranks still die with us
            pass
    status = 0
    t_start = time.time()
    try:
        for rank in range(nproc):
            e = dict(base, RANK=str(rank), LOCAL_RANK=str(rank), LOCAL_WORLD_SIZE=str(nproc))
            procs.append(subprocess.Popen([sys.executable, "-m", module] + list(train_args), env=e, cwd=cwd,
                                          preexec_fn=_die_with_parent if _LIBC is not None else None))
        while any(p.poll() is None for p in procs):
            failed = [p for p in procs if p.poll() not in (None, 0)]
            if failed:
                status = failed[0].returncode
                _stop(procs)
                break
            if timeout_s is not None and time.time() - t_start > timeout_s:
                print(f"ppdrone.launch: the ranks ran past --timeout {timeout_s:g} s; their stacks follow, "
                      "then they are terminated", file=sys.stderr, flush=True)
                on_usr1(None, None)
                time.sleep(2.0)  # faulthandler writes at once; give the pipes time to drain
                _stop(procs)
                return TIMED_OUT
            time.sleep(0.05)
        for p in procs:
            p.wait()
        if status == 0:
            status = next((p.returncode for p in procs if p.returncode != 0), 0)
    except (KeyboardInterrupt, _Terminated):
        _stop(procs)
        raise
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    return status


def main(argv: List[str] = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--" in argv:
        k = argv.index("--")
        own, rest = argv[:k], argv[k + 1:]
    else:
        own, rest = argv, []
    ap = argparse.ArgumentParser(description="Start N ppdrone.train processes with torchrun's environment "
                                             "(arguments after -- go to ppdrone.train)")
    ap.add_argument("--nproc", type=int, required=True, help="processes (ranks) on this machine")
    ap.add_argument("--timeout", type=float, metavar="S",
                    help="if the ranks run longer than S seconds: print each rank's Python stacks, terminate "
                         "them, exit 124")
    args = ap.parse_args(own)
    if not rest:
        ap.error("give the ppdrone.train arguments after --")
    try:
        status = launch(args.nproc, rest, timeout_s=args.timeout)
    except ValueError as e:  # launch() checks its arguments before it starts anything
        ap.error(str(e))
    except _Terminated:
        print("ppdrone.launch: terminated; the ranks were stopped", file=sys.stderr)
        return 128 + signal.SIGTERM
    if status == TIMED_OUT:
        print(f"ppdrone.launch: timed out after {args.timeout:g} s", file=sys.stderr)
    elif status != 0:
        print(f"ppdrone.launch: a rank exited with status {status}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
