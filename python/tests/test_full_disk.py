"""The package's writers on a full file system and in a read-only folder (small tmpfs mounts:
needs root, else skipped): one `error:` line naming the file, no temporary file, what the file
held before kept whole; with space back the same command writes it."""
import os
import subprocess
import sys

import pytest

from conftest import ROOT

from critiq_retry import runs



@pytest.fixture
def small_fs(tmp_path):
    """A 2 MB tmpfs at tmp_path/fs, and fill(): leaves it with no free byte."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path / "fs"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")

    def fill():
        with open(mnt / "filler", "wb", buffering=0) as f:
            try:
                while True:
                    f.write(b"x" * 65536)
            except OSError:
                pass

    yield mnt, fill
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def no_temporary_files(folder):
    return [p for p in folder.rglob("*") if ".tmp" in p.name] == []


def test_write_atomic_keeps_the_old_file_on_a_full_disk(small_fs):
    mnt, fill = small_fs
    path = mnt / "summary.md"
    runs.write_atomic(str(path), "old\n")
    fill()
    with pytest.raises(runs.WriteError, match=r"cannot write '.*summary.md': No space left on device"):
        runs.write_atomic(str(path), "new " * 100000)
    assert path.read_text() == "old\n" and no_temporary_files(mnt)
    os.unlink(mnt / "filler")
    runs.write_atomic(str(path), "new\n")
    assert path.read_text() == "new\n"


def test_write_atomic_in_a_read_only_folder(small_fs):
    mnt, _ = small_fs
    runs.write_atomic(str(mnt / "a.json"), "{}")
    subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
    try:
        with pytest.raises(runs.WriteError, match=r"cannot write '.*a.json': Read-only file system"):
            runs.write_atomic(str(mnt / "a.json"), '{"x": 1}')
        assert (mnt / "a.json").read_text() == "{}"
    finally:
        subprocess.run(["mount", "-o", "remount,rw", str(mnt)], check=True)


def test_the_report_on_a_full_disk_says_so_in_one_line(small_fs):
    mnt, fill = small_fs
    paper = os.path.join(ROOT, "results", "paper")  # the paper experiment's run folders, in git
    out = mnt / "report"
    cmd = [sys.executable, "-m", "critiq_retry.report", paper, "--out", str(out)]
    fill()
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [f"error: cannot write '{out}/results.md': No space left on device"]
    assert no_temporary_files(mnt) and not (out / "results.md").exists()
    os.unlink(mnt / "filler")
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (out / "results.md").read_text().startswith("|") and (out / "success.png").exists()
