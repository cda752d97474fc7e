"""A DataLoader worker's SIGTERM: its main process's ends it at once, one from anyone else is deferred.

A stand-in main process forks a worker as torch's DataLoader does on Linux (the child has one thread) and
runs the real worker init in it, with a 1 s grace.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from tests.helpers import REPO

_MAIN = """
import json, os, signal, subprocess, sys, time
import framework.data.loader as loader
loader.WORKER_SIGTERM_GRACE_S = 1
read, write = os.pipe()
worker = os.fork()
if worker == 0:
    loader._worker_init(0)
    os.write(write, b"r")
    time.sleep(60)
    os._exit(0)
os.read(read, 1)
start = time.monotonic()
alive_after_first = None
if sys.argv[1] == "main":
    os.kill(worker, signal.SIGTERM)
else:  # sent by another process, as SLURM's or pkill's is; a second one does not postpone the end
    subprocess.run(["kill", "-TERM", str(worker)], check=True)
    time.sleep(0.5)
    alive_after_first = os.waitpid(worker, os.WNOHANG) == (0, 0)
    subprocess.run(["kill", "-TERM", str(worker)], check=True)
_, status = os.waitpid(worker, 0)
print(json.dumps({
    "exit_code": os.waitstatus_to_exitcode(status), "seconds": time.monotonic() - start,
    "alive_after_first": alive_after_first,
}))
"""


def _signal_a_worker(sender: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-c", _MAIN, sender], capture_output=True, text=True, env=env, timeout=60, check=True
    )
    return json.loads(done.stdout)


def test_sigterm_from_the_main_process_ends_the_worker_at_once() -> None:
    result = _signal_a_worker("main")
    assert result["exit_code"] == 128 + 15 and result["seconds"] < 0.9  # before the 1 s grace


def test_sigterm_from_elsewhere_is_deferred_by_the_grace() -> None:
    result = _signal_a_worker("elsewhere")
    assert result["alive_after_first"] is True, "a SIGTERM from outside killed the worker instead of waiting"
    assert result["exit_code"] == -14  # SIGALRM: the grace ran out
    assert 0.9 <= result["seconds"] < 5
