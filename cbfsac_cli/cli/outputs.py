"""Where a command writes a file or a folder the user named: checked before any work, written with one line on
failure (a missing folder, a folder where a file should be, no permission), never a traceback."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

from cbfsac_cli.errors import UsageError

T = TypeVar("T")


def output_file(path: Path, option: str) -> Path:
    """`path` as a file to (over)write: its folder must exist (a typo must not grow a directory tree) and be
    writable, and the path must not be a folder. UsageError naming `option` otherwise."""
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a directory; name a file in it")
    if not folder.is_dir():
        what = "is not a directory" if folder.exists() else "does not exist"
        raise UsageError(f"{option} {path}: directory {folder} {what}; create it first or fix the path")
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"{option} {path}: the file exists and is not writable")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: directory {folder} is not writable")
    return path


def output_dir(path: Path, option: str) -> Path:
    """`path` as a folder to write into, created (with its parents) when missing; UsageError naming `option`
    when it is a file or cannot be created or written."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: is a file, not a directory; name a directory")
    with writing(option, path):
        path.mkdir(parents=True, exist_ok=True)
    if not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: directory is not writable")
    return path


@contextmanager
def writing(option: str, path: Path) -> Iterator[None]:
    """An OSError while writing `path` (full disk, permission, a read-only file system) as one UsageError line."""
    try:
        yield
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write: {exc.strerror or exc}") from None


def write_with(option: str, path: Path, write: Callable[[], T]) -> T:
    """write() inside writing(option, path)."""
    with writing(option, path):
        return write()
