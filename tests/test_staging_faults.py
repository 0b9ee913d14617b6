"""Faults while a directory is staged (``staging.staged_directory``, used by ``lerobot-chronos-record`` and the
feature cache): no space or no permission at either rename keeps the old directory and says so; a recorder killed
mid-episode by SIGINT leaves nothing, by SIGKILL only a hidden staging folder that the next run deletes."""

import errno
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from lerobot.datasets import LeRobotDataset

from lerobot_chronos import staging
from lerobot_chronos.sim import record
from lerobot_chronos.staging import remove_stale_staging, staged_directory

REAL_REPLACE = os.replace


def old_dataset(root: Path) -> Path:
    root.mkdir(parents=True)
    (root / "data.txt").write_text("old")
    return root


def tree(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): p.read_text() for p in sorted(folder.rglob("*")) if p.is_file()}


def fail_rename(monkeypatch, code: int, *, source: Path | None = None, destination: Path | None = None, times=1):
    """os.replace raises OSError(code) the first ``times`` times it moves ``source`` away or onto ``destination``."""
    failures = []

    def replace(src, dst):
        if (Path(src) == source or Path(dst) == destination) and len(failures) < times:
            failures.append(dst)
            raise OSError(code, os.strerror(code), str(src))
        REAL_REPLACE(src, dst)

    monkeypatch.setattr(staging.os, "replace", replace)


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES], ids=["no-space", "no-permission"])
def test_a_failed_final_rename_keeps_the_old_directory_and_says_so(tmp_path, monkeypatch, code):
    root = old_dataset(tmp_path / "ds")
    fail_rename(monkeypatch, code, destination=root)  # the new copy cannot be moved into place
    with pytest.raises(OSError) as caught, staged_directory(root, overwrite=True) as new:
        new.mkdir()
        (new / "data.txt").write_text("new")
    assert caught.value.errno == code and isinstance(caught.value, PermissionError) == (code == errno.EACCES)
    message = str(caught.value)
    assert os.strerror(code) in message and f"could not be moved to {root}, which keeps the previous directory" in message
    assert tree(root) == {"data.txt": "old"} and list(tmp_path.iterdir()) == [root]


def test_if_the_old_directory_cannot_be_put_back_either_the_error_says_where_it_is(tmp_path, monkeypatch):
    root = old_dataset(tmp_path / "ds")
    fail_rename(monkeypatch, errno.ENOSPC, destination=root, times=2)
    with pytest.raises(OSError, match="could not be put back to .*; it is kept at .*ds.replaced"):
        with staged_directory(root, overwrite=True) as new:
            new.mkdir()
    [holder] = tmp_path.iterdir()  # kept, with the old directory in it
    assert tree(holder / "ds.replaced") == {"data.txt": "old"}


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES], ids=["no-space", "no-permission"])
def test_a_failed_move_aside_keeps_the_old_directory_and_says_so(tmp_path, monkeypatch, code):
    root = old_dataset(tmp_path / "ds")
    fail_rename(monkeypatch, code, source=root)
    with pytest.raises(OSError, match=f"{os.strerror(code)}: {root} could not be moved aside; it is unchanged"):
        with staged_directory(root, overwrite=True) as new:
            new.mkdir()
    assert tree(root) == {"data.txt": "old"} and list(tmp_path.iterdir()) == [root]


def test_a_failed_rename_without_an_old_directory_creates_nothing(tmp_path, monkeypatch):
    root = tmp_path / "ds"
    fail_rename(monkeypatch, errno.ENOSPC, destination=root)
    with pytest.raises(OSError, match=f"could not be moved to {root}, which was not created"):
        with staged_directory(root, overwrite=False) as new:
            new.mkdir()
    assert list(tmp_path.iterdir()) == []


def test_no_space_while_writing_keeps_the_old_directory(tmp_path):
    root = old_dataset(tmp_path / "ds")
    with pytest.raises(OSError, match="No space left"), staged_directory(root, overwrite=True) as new:
        new.mkdir()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert tree(root) == {"data.txt": "old"} and list(tmp_path.iterdir()) == [root]


@pytest.fixture
def lock_renames():
    """``lock(folder)``: from then on the kernel itself refuses to rename entries of ``folder``: mode 0o555, or for
    root, whom modes do not stop, the immutable attribute (chattr +i). Undone at teardown."""
    undo = []

    def lock(folder: Path) -> None:
        if os.geteuid() != 0:
            folder.chmod(0o555)
            undo.append(["chmod", "755", str(folder)])
        elif subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0:
            undo.append(["chattr", "-i", str(folder)])
        else:
            pytest.skip("root on a file system without the immutable attribute: no real permission error to cause")

    yield lock
    for command in undo:
        subprocess.run(command, check=True)


def test_a_real_permission_error_at_the_rename_keeps_the_old_directory(tmp_path, lock_renames):
    parent = tmp_path / "parent"
    root = old_dataset(parent / "ds")
    with pytest.raises(PermissionError, match=f"{root} could not be moved aside; it is unchanged"):
        with staged_directory(root, overwrite=True) as new:
            new.mkdir()
            (new / "data.txt").write_text("new")
            lock_renames(parent)
    assert tree(root) == {"data.txt": "old"}


# --- Staging folders of killed runs --------------------------------------------------------------------------


def dead_pid() -> int:
    """The id of a process that has exited and been reaped."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def stale_staging(root: Path, pid: int, host: str | None = None) -> Path:
    """A staging folder as ``staged_directory`` names it, left by process ``pid`` (of this host by default)."""
    prefix = staging._staging_prefix(root) if host is None else f".{root.name}.partial-{host}-"
    holder = root.parent / f"{prefix}{pid}-abc123"
    (holder / root.name / "meta").mkdir(parents=True)
    (holder / root.name / "meta" / "info.json").write_text("{}")
    return holder


def test_the_next_run_deletes_the_staging_folders_of_dead_processes_only(tmp_path):
    root = tmp_path / "ds"
    dead = stale_staging(root, dead_pid())
    alive = stale_staging(root, os.getpid())  # a recording still running
    elsewhere = stale_staging(root, dead_pid(), host="another-host")  # a shared file system: not ours to judge
    unrelated = stale_staging(tmp_path / "other", dead_pid())
    with staged_directory(root, overwrite=False) as new:
        new.mkdir()
    assert not dead.exists() and alive.exists() and elsewhere.exists() and unrelated.exists() and root.is_dir()


def test_a_directory_moved_aside_by_a_killed_run_is_put_back(tmp_path):
    """Killed between its two renames: the old directory sits in the staging folder and ``root`` is missing."""
    root = tmp_path / "ds"
    holder = stale_staging(root, dead_pid())
    old_dataset(holder / "ds.replaced")
    remove_stale_staging(root)
    assert tree(root) == {"data.txt": "old"} and list(tmp_path.iterdir()) == [root]


def start_recorder(root: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "lerobot_chronos.sim.record", "--task", "transfer_cube", "--num-episodes", "20",
           "--root", str(root), "--no-progress"]
    # SIGINT as from a terminal's Ctrl-C: a suite started as a shell's background job runs with SIGINT ignored,
    # which the child would inherit (Python then installs no KeyboardInterrupt handler and records to the end).
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def wait_until_recording(root: Path, child: subprocess.Popen, timeout: float = 180.0) -> None:
    """Until the staged dataset's metadata exists: LeRobotDataset.create has run, the first episode is underway."""
    deadline = time.monotonic() + timeout
    while not list(root.parent.glob(f".{root.name}.partial-*/{root.name}/meta/info.json")):
        assert child.poll() is None, child.communicate()[0]
        assert time.monotonic() < deadline, "the recorder did not start"
        time.sleep(0.05)


def test_a_recorder_killed_mid_episode_leaves_no_dataset_and_the_next_run_succeeds(tmp_path):
    """Two real ``lerobot-chronos-record`` processes at once (to pay the start-up once), one stopped by SIGINT
    (Ctrl-C), one by SIGKILL, each once its staging folder holds a dataset being written."""
    roots = {signal.SIGINT: tmp_path / "sigint" / "ds", signal.SIGKILL: tmp_path / "sigkill" / "ds"}
    children = {sig: start_recorder(root) for sig, root in roots.items()}
    for sig, child in children.items():
        wait_until_recording(roots[sig], child)
        child.send_signal(sig)
    outputs = {sig: child.communicate(timeout=120)[0] for sig, child in children.items()}

    assert children[signal.SIGINT].returncode == 130, outputs[signal.SIGINT]
    assert "interrupted; nothing was written to" in outputs[signal.SIGINT]
    assert list(roots[signal.SIGINT].parent.iterdir()) == []  # Ctrl-C cleans up after itself
    assert children[signal.SIGKILL].returncode == -signal.SIGKILL
    [left] = roots[signal.SIGKILL].parent.iterdir()  # SIGKILL cannot: its hidden staging folder stays ...
    assert left.name.startswith(".ds.partial-") and not roots[signal.SIGKILL].exists()

    root = roots[signal.SIGKILL]  # ... until the next run to the same root, which succeeds
    summary = record.record_dataset("transfer_cube", root, num_episodes=1, progress=False)
    assert LeRobotDataset(summary.repo_id, root=root).num_episodes == 1
    assert list(root.parent.iterdir()) == [root]
