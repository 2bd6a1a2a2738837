"""The evaluation's pool workers stop when the evaluation process that spawned them dies
(a killed ``motions-eval`` once left its workers writing samples for an hour)."""

import os
import subprocess
import sys
import time

import pytest

PARENT = r"""
import multiprocessing as mp, os, sys, time
from concurrent.futures import ProcessPoolExecutor
from motions_training.evaluation.runner import _worker_init

def job():
    time.sleep(120)

if __name__ == "__main__":
    ex = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=_worker_init, initargs=(1, os.getpid()))
    ex.submit(job)
    while not mp.active_children():
        time.sleep(0.05)
    print(mp.active_children()[0].pid, flush=True)
    time.sleep(1.0)
    os._exit(0)                       # dies without shutting the pool down, as a SIGKILL would
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:       # a zombie is gone for our purpose
        return f.read().split()[2] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_worker_exits_when_its_evaluation_dies(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True)
    worker = int(parent.stdout.readline())
    parent.wait(timeout=60)                    # the worker holds the pipe open, so wait on the process
    parent.stdout.close()
    deadline = time.monotonic() + 20
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.2)
    alive = _alive(worker)
    if alive:
        os.kill(worker, 9)
    assert not alive, "the worker outlived its evaluation"
