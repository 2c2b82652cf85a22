"""Atomic file writes: a crash never leaves a half-written output.

Every writer in hl, edits and segmentation goes through :func:`atomic_path`,
which hands out a temporary name in the destination folder and renames it
over the destination only when the block finished without an exception.
Output folders: a command checks its ``-o`` with :func:`check_output_dir`
before it loads anything, and creates the missing folders with
:func:`make_dirs` only once its inputs are good.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from .errors import InputError


def _new_file_mode() -> int:
    """Permissions of a new file: what ``open()`` would give (mkstemp alone makes them 0600)."""
    try:  # Linux: read the umask without changing it (changing it races with other threads)
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def check_writable_dir(folder: str | os.PathLike) -> Path:
    """Raise :class:`InputError` unless ``folder`` exists and files can be created in it.

    Writability is tried, not guessed from permission bits (which say yes to
    root on a read-only file system): an anonymous temporary file is opened
    in the folder and closed again, which leaves no entry behind.
    """
    folder = Path(folder)
    if not folder.exists():
        raise InputError(f"{folder}: output folder does not exist")
    if not folder.is_dir():
        raise InputError(f"{folder}: output folder is not a directory")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{folder}: output folder is not writable")
    try:
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        raise InputError(f"{folder}: output folder is not writable ({exc.strerror or type(exc).__name__})") from None
    return folder


def _missing_folders(path: Path) -> list[Path]:
    """``path`` and the folders above it that do not exist, innermost first (a dangling symlink exists)."""
    missing = []
    while not (path.exists() or path.is_symlink()) and path != path.parent:
        missing.append(path)
        path = path.parent
    return missing


def check_output_dir(folder: str | os.PathLike) -> Path:
    """Raise :class:`InputError` unless ``folder`` is, or can be made, a folder that files can be written in.

    What a command calls on its ``-o`` (or on the folder ``-o`` names a file
    in) before it loads anything: missing folders are fine when the nearest
    existing one above them is a writable folder, since :func:`make_dirs`
    creates them once the inputs are checked. Creates nothing.

    Examples
    --------
    >>> check_output_dir("runs/cow-hat")     # doctest: +SKIP
    PosixPath('runs/cow-hat')
    """
    folder = Path(folder)
    missing = _missing_folders(folder)
    existing = missing[-1].parent if missing else folder
    if not existing.exists():
        what = "a broken symbolic link" if existing.is_symlink() else "does not exist"
        raise InputError(f"{existing}: {what} (in the way of the output folder {folder})")
    if not existing.is_dir():
        where = "" if existing == folder else f" (cannot create the output folder {folder} there)"
        raise InputError(f"{existing}: exists and is not a directory{where}")
    check_writable_dir(existing)
    return folder


def make_dirs(folder: str | os.PathLike) -> list[Path]:
    """Create ``folder`` and its missing parents; return the folders created, outermost first.

    Call after :func:`check_output_dir` and the input checks, right before
    writing, so that a command that stops on bad input leaves no new empty
    folder behind; where something can still fail after this, hand the
    returned list to :func:`remove_empty_dirs` on the way out.
    """
    created: list[Path] = []
    for path in reversed(_missing_folders(Path(folder))):
        try:
            path.mkdir()
        except FileExistsError:  # made meanwhile by another process: fine if it is a folder
            if not path.is_dir():
                remove_empty_dirs(created)
                raise InputError(f"{path}: exists and is not a directory") from None
            continue
        except OSError as exc:
            remove_empty_dirs(created)
            raise InputError(f"{path}: cannot create this folder ({exc.strerror or type(exc).__name__})") from None
        created.append(path)
    return created


def remove_empty_dirs(created: list[Path]) -> None:
    """Remove the folders of ``created`` (from :func:`make_dirs`) that hold nothing but empty folders."""
    import shutil

    for folder in reversed(created):
        if folder.is_dir() and not folder.is_symlink() and all(
                p.is_dir() and not p.is_symlink() for p in folder.rglob("*")):
            shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary file keeps the destination's suffix so that writers which
    pick a format from the extension (trimesh, PIL, numpy) behave the same.
    Before the rename the data is flushed to disk and the file gets the
    permissions a plain ``open()`` would have given it (or those of the file
    it replaces), so a crash leaves either the old file or the new one,
    never a part of one.

    Examples
    --------
    >>> with atomic_path("out.npy") as tmp:          # doctest: +SKIP
    ...     np.save(tmp, array)
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, cannot write a file there")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix="".join(path.suffixes) or ".tmp", dir=folder)
    except FileNotFoundError:
        raise InputError(f"{folder}: output folder does not exist") from None
    except OSError as exc:
        raise InputError(f"{folder}: cannot write there ({exc.strerror or type(exc).__name__})") from None
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        try:
            mode = path.stat().st_mode & 0o7777
        except OSError:
            mode = _new_file_mode()
        os.chmod(tmp, mode)
        _fsync(tmp)
        os.replace(tmp, path)
        _fsync(folder, directory=True)
    finally:
        if tmp.exists():
            tmp.unlink()


def _fsync(path: Path, directory: bool = False) -> None:
    """Flush ``path`` to disk; best effort (some file systems refuse it for folders)."""
    try:
        fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))
