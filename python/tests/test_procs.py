"""run_parallel: every item finishes once, never more than `jobs` at a time, start failures too."""
import subprocess
import sys

from critiq_retry.local_backend import run_parallel


def test_every_item_finishes_once_within_the_job_limit():
    items = ["ok", "fail", "missing", "ok2"]
    seen, most = [], [0]

    def start(item):
        if item == "missing":
            raise FileNotFoundError("no such binary")
        code = "import time; time.sleep(0.3); raise SystemExit(%d)" % (3 if item == "fail" else 0)
        return subprocess.Popen([sys.executable, "-c", code])

    def finish(item, proc, error):
        seen.append((item, None if proc is None else proc.returncode, type(error).__name__))

    def tick(running, changed):
        most[0] = max(most[0], len(running))

    run_parallel(items, 2, start, finish, tick, poll_s=0.05)
    assert sorted(seen) == [("fail", 3, "NoneType"), ("missing", None, "FileNotFoundError"),
                            ("ok", 0, "NoneType"), ("ok2", 0, "NoneType")]
    assert most[0] == 2
