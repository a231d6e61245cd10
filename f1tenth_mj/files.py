"""Writing results safely: a file is replaced whole or not at all, and a failed start leaves no folder behind."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO


@contextlib.contextmanager
def replacing(path) -> Iterator[Path]:
    """A temporary path beside `path` that replaces `path` once the block succeeds; on failure it is removed and
    `path` is as it was. For writers that want a path rather than a file (torch, video); the temporary name is
    hidden (a leading dot) and ends in `path`'s own suffix, for writers that choose their format by it."""
    path = Path(path)
    handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(handle)
    tmp = Path(name)
    tmp.chmod(_mode_of(path))  # mkstemp makes it private; the result gets the permissions a plain open gives
    try:
        yield tmp
        with tmp.open("rb") as f:  # on disk before the rename: a power cut must not leave an empty file
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _mode_of(path: Path) -> int:
    """The permissions of the file being replaced, else those a new file gets under the umask."""
    if path.exists():
        return path.stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def replaced(path, mode: str = "w", **open_kwargs) -> Iterator[IO]:
    """An open file whose contents replace `path` once the block succeeds (see `replacing`)."""
    with replacing(path) as tmp, tmp.open(mode, **open_kwargs) as f:
        yield f


def write_text(path, text: str) -> None:
    """Replaces a text file at once: a reader (or an interruption) never sees half of it."""
    with replaced(path) as f:
        f.write(text)


@contextlib.contextmanager
def removed_on_failure(folder, keep: Callable[[Path], bool]) -> Iterator[None]:
    """Removes `folder` again if the block fails, `folder` did not exist before it and `keep(folder)` is false
    (nothing worth keeping was written), with the parents the block made for it: a failed start leaves no
    half-made folder to block the next one."""
    folder = Path(folder)
    created = None  # the outermost folder the block may create
    for candidate in (folder, *folder.parents):
        if candidate.exists():
            break
        created = candidate
    try:
        yield
    except BaseException:
        if created is not None and created.is_dir() and not (folder.is_dir() and keep(folder)):
            shutil.rmtree(created)
        raise
