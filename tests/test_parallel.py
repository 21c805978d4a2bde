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


RESUMABLE = """
import sys, time
from pathlib import Path
from hwm.parallel import parallel_map

OUT = Path(sys.argv[1])
GRACE = float(sys.argv[2])
SLOW = float(sys.argv[3])

def job(i):
    time.sleep(0.3 if i == 0 else SLOW)
    (OUT / f"{i}.done").write_text(str(i * i))  # each item keeps its own result, as episodes do
    return i

if __name__ == "__main__":
    todo = [i for i in range(8) if not (OUT / f"{i}.done").exists()]
    try:
        for i in parallel_map(job, todo, workers=2, grace=GRACE):
            print(f"result {i}", flush=True)
    except KeyboardInterrupt:
        sys.exit(130)
"""


def _start(script, out, grace: float, slow: float) -> subprocess.Popen:
    # A session of its own: the signal goes to the whole process group, workers included, as a terminal sends it.
    return subprocess.Popen([sys.executable, str(script), str(out), str(grace), str(slow)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _results(folder):
    return {p.name: p.read_text() for p in folder.glob("*.done")}


def test_ctrl_c_stops_a_two_worker_run_and_the_same_command_resumes_it(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(RESUMABLE)
    cut, whole = tmp_path / "cut", tmp_path / "whole"
    cut.mkdir()
    whole.mkdir()
    proc = _start(script, cut, 1.0, 1.5)
    assert proc.stdout.readline().startswith("result")  # the first result is in
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert time.time() - t0 < 5, "the run went on after Ctrl-C"
    assert proc.returncode == 130, err
    assert "run the same command again to resume" in err and "Traceback" not in err, err
    assert len(_results(cut)) < 8  # it stopped scheduling: the queue was not drained
    rerun = _start(script, cut, 1.0, 0.1)
    assert rerun.wait(timeout=60) == 0
    done = _start(script, whole, 1.0, 0.1)
    assert done.wait(timeout=60) == 0
    assert _results(cut) == _results(whole) and len(_results(whole)) == 8


def test_a_second_ctrl_c_stops_at_once_without_the_grace_period(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(RESUMABLE)
    proc = _start(script, tmp_path, 60.0, 60.0)
    assert proc.stdout.readline().startswith("result")
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(0.5)
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert time.time() - t0 < 5 and proc.returncode == 130, err
