"""Output paths checked before any work: a run that cannot write its result is refused in one line at the
start, not after an epoch or a scene, and the probe leaves no folder behind."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from targo.core.errors import ConfigError, StorageError


def check_writable(directory: Path, keep: bool = True, what: str = "logs directory") -> None:
    """Fail early, with one line, if `directory` cannot be made or written. With `keep` False the folders the
    probe had to make are removed again, so a run refused later leaves nothing behind."""
    directory = Path(directory)
    made = [d for d in (directory, *directory.parents) if not d.exists()]
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise StorageError(f"{what} {str(directory)!r} is not writable: {e.strerror or e}") from None
    if not keep:
        for d in made:  # deepest first
            try:
                d.rmdir()
            except OSError:
                break


def check_output_file(path: Path, what: str) -> None:
    """Fail early, with one line, when the file `path` cannot be written: it is a folder, or its folder
    cannot be made or written. Nothing is created."""
    path = Path(path)
    if path.is_dir():
        raise StorageError(f"{what} {str(path)!r} is a folder: give a file name")
    check_writable(path.parent, keep=False, what=f"the folder of {what}")


def usable_path(path: str | Path, what: str) -> Path:
    """`path` as a Path, or one ConfigError line when no file system could hold it (a NUL byte, a name over
    255 bytes, over 4096 bytes in all), checked without touching the disk."""
    text = str(path)
    if "\0" in text:
        raise ConfigError(f"{what}: a path cannot hold a NUL character")
    if len(os.fsencode(text)) > 4096 or any(len(os.fsencode(part)) > 255 for part in Path(text).parts):
        raise ConfigError(f"{what}: path too long ({len(text)} characters; at most 255 per name)")
    return Path(text)


def check_output_folder(path: Path, what: str) -> None:
    """Fail early, with one line, when the folder `path` cannot be made or written (a file is there, or its
    parent cannot be written). Nothing is created."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise StorageError(f"{what} {str(path)!r} exists and is not a folder")
    check_writable(path, keep=False, what=what)


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISLNK, "a symbolic link"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def check_regular_file(path: Path, what: str) -> None:
    """One line when `path` exists and is not a regular file (a FIFO would block the reader forever, a device
    or a folder cannot be appended to); nothing is opened. A missing path is fine: it will be made."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as e:
        raise StorageError(f"{what} {str(path)!r} cannot be read: {e.strerror or e}") from None
    if not stat.S_ISREG(mode):
        raise StorageError(f"{what} {str(path)!r} is {_kind(mode)}, not a file")


def check_folder(path: Path, what: str) -> None:
    """One line when `path` exists and is not a folder; a missing one is fine."""
    if path.exists() and not path.is_dir():
        raise StorageError(f"{what} {str(path)!r} exists and is not a folder")
