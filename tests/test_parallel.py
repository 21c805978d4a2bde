import os
import signal
import subprocess
import sys
import time

from hwm.parallel import parallel_map

SCRIPT = """
import os, sys, time
from hwm.parallel import parallel_map

def job(i):
    open(os.path.join(sys.argv[1], f"{os.getpid()}.pid"), "w").close()
    time.sleep(60)
    return i

if __name__ == "__main__":
    for _ in parallel_map(job, range(8), workers=2):
        pass
"""


def _square(x):
    return x * x


def test_parallel_map_returns_every_result():
    assert sorted(parallel_map(_square, range(6), workers=2)) == [0, 1, 4, 9, 16, 25]


def test_workers_of_a_killed_run_stop_instead_of_finishing_its_queue(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    main = subprocess.Popen([sys.executable, str(script), str(tmp_path)], stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while len(list(tmp_path.glob("*.pid"))) < 2 and time.time() < deadline:
        time.sleep(0.2)
    pids = [int(p.stem) for p in tmp_path.glob("*.pid")]
    assert len(pids) == 2
    os.kill(main.pid, signal.SIGKILL)
    main.wait()
    deadline = time.time() + 10
    alive = pids
    while alive and time.time() < deadline:
        time.sleep(0.2)
        alive = [p for p in pids if _state(p) != "Z"]
    assert not alive, f"workers {alive} outlived the killed main process"


def _state(pid):
    """The process's state letter; "Z" (zombie) also for one that is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0]
    except OSError:
        return "Z"
