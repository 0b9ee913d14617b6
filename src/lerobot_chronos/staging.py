"""Write a directory whole or not at all: build it in a hidden sibling, rename it into place at the end."""

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def staged_directory(root: Path, overwrite: bool) -> Iterator[Path]:
    """Yield an empty staging path; on success it replaces ``root`` in one rename, on any error it is deleted.

    ``root`` is refused if it exists and ``overwrite`` is False (checked before and after the work). With
    ``overwrite`` the old directory is only removed once the new one is complete.
    """
    root = Path(root)
    if root.exists() and not overwrite:
        raise FileExistsError(f"{root} already exists. Choose another path, or pass --overwrite to replace it.")
    root.parent.mkdir(parents=True, exist_ok=True)
    holder = Path(tempfile.mkdtemp(prefix=f".{root.name}.partial-", dir=root.parent))
    staging = holder / root.name
    try:
        yield staging
        if root.exists():
            if not overwrite:
                raise FileExistsError(f"{root} appeared while it was being written; the new copy was discarded.")
            os.replace(root, holder / f"{root.name}.replaced")
        os.replace(staging, root)
    finally:
        shutil.rmtree(holder, ignore_errors=True)
