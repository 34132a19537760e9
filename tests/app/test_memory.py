import os
import subprocess
import sys
import time

from app.memory import MemoryWatch, tree_pss

# holds about 200 MB, then forks a child that only reads it, and waits
_HOLDER = """
import os, sys, time
import numpy as np
a = np.ones(200 << 17)  # 200 MB, touched
if os.fork() == 0:
    s = float(a[::4096].sum())  # reads: the pages stay shared
    time.sleep(60)
    os._exit(0)
print("ready", flush=True)
time.sleep(60)
"""


def _holder():
    p = subprocess.Popen([sys.executable, "-c", _HOLDER], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "ready"
    time.sleep(0.5)
    return p


def test_tree_pss_counts_pages_shared_by_a_forked_child_once():
    p = _holder()
    try:
        pss = tree_pss(p.pid)
        rss = 0
        for line in open(f"/proc/{p.pid}/status"):
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1]) * 1024
        assert 200e6 < pss < 200e6 + 150e6  # the array once, plus two interpreters
        assert pss < 1.5 * rss  # summing RSS would count the 200 MB twice
    finally:
        p.kill()
        p.wait()


def test_the_watch_fires_once_over_its_limit_and_not_under_it():
    p = _holder()
    try:
        calls = []
        under = MemoryWatch(p.pid, 2 << 30, calls.append)
        assert not under.check() and calls == [] and under.peak > 200e6
        over = MemoryWatch(p.pid, 100 << 20, calls.append, interval_s=0.05).start()
        deadline = time.monotonic() + 5
        while not over.exceeded and time.monotonic() < deadline:
            time.sleep(0.05)
        over.stop()
        assert over.exceeded and len(calls) == 1 and calls[0] > 100 << 20
    finally:
        p.kill()
        p.wait()


def test_a_cli_run_estimated_over_its_budget_is_refused_before_any_work(tmp_path):
    r = subprocess.run([sys.executable, "-m", "app.cli", "run", "--out", str(tmp_path / "o"), "--quiet",
                        "--memory-budget", "250M"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "needs about" in lines[0] and "memory budget of 250 MiB" in lines[0], lines[0]
    assert not os.path.exists(tmp_path / "o")
