"""Write a directory whole or not at all: build it in a hidden sibling, rename it into place at the end.

The sibling, ``.<name>.partial-<host>-<pid>-<random>/``, holds the directory being built and, during the final
swap, the directory it replaces; no path a user passes points into it. An error or Ctrl-C deletes it. A process
killed outright (SIGKILL, a power cut) leaves it behind: the next ``staged_directory`` for the same root deletes
the siblings of this host's dead processes, after putting back a directory one of them had moved aside for its
replacement and not replaced (a kill between the two renames).
"""

import contextlib
import glob
import os
import shutil
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def staged_directory(root: Path, overwrite: bool) -> Iterator[Path]:
    """Yield an empty staging path; on success it replaces ``root`` in one rename, on any error it is deleted.

    ``root`` is refused if it exists and ``overwrite`` is False (checked before and after the work). With
    ``overwrite`` the old directory is only removed once the new one is in place: if a rename fails (no space,
    no permission), the OSError says so and ``root`` keeps the old directory.
    """
    root = Path(root)
    root.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(root)
    if root.exists() and not overwrite:
        raise FileExistsError(f"{root} already exists. Choose another path, or pass --overwrite to replace it.")
    holder = Path(tempfile.mkdtemp(prefix=f"{_staging_prefix(root)}{os.getpid()}-", dir=root.parent))
    staging, replaced = holder / root.name, _replaced(holder, root)
    try:
        yield staging
        if root.exists():
            if not overwrite:
                raise FileExistsError(f"{root} appeared while it was being written; the new copy was discarded.")
            _rename(root, replaced, f"{root} could not be moved aside; it is unchanged and the new copy was discarded")
        kept = "keeps the previous directory" if replaced.exists() else "was not created"
        _rename(staging, root, f"the new copy could not be moved to {root}, which {kept}")
    finally:
        if replaced.exists() and not root.exists():  # the new copy did not arrive: the old directory goes back
            _rename(replaced, root, f"the previous directory could not be put back to {root}; it is kept at {replaced}")
        shutil.rmtree(holder, ignore_errors=True)


def remove_stale_staging(root: Path) -> None:
    """Delete the staging siblings of ``root`` that this host's dead processes left.

    A directory such a process had moved aside (``<name>.replaced``) while ``root`` is missing goes back to
    ``root`` first: the replacement never arrived, so the old directory stands.
    """
    prefix = _staging_prefix(root)
    for holder in sorted(root.parent.glob(glob.escape(prefix) + "*")):
        pid = holder.name[len(prefix) :].split("-", 1)[0]
        if not pid.isdigit() or _process_alive(int(pid)):
            continue
        if _replaced(holder, root).is_dir() and not root.exists():
            os.replace(_replaced(holder, root), root)
        shutil.rmtree(holder, ignore_errors=True)


def _staging_prefix(root: Path) -> str:
    """The host is part of the name: on a shared file system only this host's process ids can be checked."""
    return f".{root.name}.partial-{socket.gethostname()}-"


def _replaced(holder: Path, root: Path) -> Path:
    return holder / f"{root.name}.replaced"


def _process_alive(pid: int) -> bool:
    if os.name != "posix":
        return True  # os.kill(pid, 0) would terminate the process on Windows: never judged dead there
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _rename(source: Path, destination: Path, consequence: str) -> None:
    """os.replace, its OSError (ENOSPC, EACCES, ...) raised again with what it means for the directories."""
    try:
        os.replace(source, destination)
    except OSError as error:
        advice = f"free space or fix the permissions of {destination.parent}, then run again"
        raise OSError(error.errno, f"{error.strerror or error}: {consequence}; {advice}.") from error
