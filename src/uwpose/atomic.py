"""Write outputs to a temporary path and rename them into place when complete.

Every stage writes through these helpers, so a failed or interrupted stage leaves
either the previous output or nothing, never a half-written one. A writer holds an
exclusive lock on its target (``.NAME.lock``) while it writes, so a second writer of the
same target is refused at once instead of one silently discarding the other's work; a
full file system ends the write with a message naming the target (``require_space``
refuses before a large write whose size is known).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import json
import math
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uwpose.errors import (  # OutputError re-exported: uwpose.atomic.OutputError
    ConfigError,
    DatasetError,
    InputNotFoundError,
    OutputError,
)

# Errors of a full file system or an exhausted quota.
_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
# require_space wants this much more than the estimate: file system metadata, logs and
# other writers need room too, and an estimate is an estimate.
SPACE_MARGIN_FRACTION = 0.05
SPACE_MARGIN_BYTES = 16 * 10**6
_MB = 10**6


def _host() -> str:
    return socket.gethostname().replace(os.sep, "_").replace("-", "_") or "localhost"


def _temp_prefix(target: Path, kind: str = "tmp") -> str:
    """``.NAME.tmp-HOST-PID-``: who made a temporary sibling, so that a later writer can
    tell a dead writer's leftover (removed) from a live writer's file (kept)."""
    return f".{target.name}.{kind}-{_host()}-{os.getpid()}-"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def remove_stale_temps(target: str | os.PathLike) -> list[Path]:
    """Remove the temporary siblings of ``target`` whose writer on this host has died.

    A kill -9 or a power cut leaves ``.NAME.tmp-*`` (up to 330 MB for last.ckpt) and,
    between the two renames of a directory replacement, ``.NAME.old-*`` with no target:
    that one is put back. Siblings of other hosts (a shared file system) and of older
    releases (no pid in the name) are left alone. Returns what was removed or restored."""
    target = Path(target)
    pattern = re.compile(
        rf"^\.{re.escape(target.name)}\.(tmp|old)-{re.escape(_host())}-(\d+)(-[a-z0-9_]*)?$"
    )
    try:
        siblings = list(target.parent.iterdir())
    except OSError:
        return []
    cleaned = []
    for path in siblings:
        if path.name == _lock_path(target).name:
            if _remove_unheld_lock(path):
                cleaned.append(path)
            continue
        match = pattern.match(path.name)
        if not match or int(match.group(2)) == os.getpid() or _pid_alive(int(match.group(2))):
            continue
        if match.group(1) == "old" and not target.exists() and not target.is_symlink():
            os.replace(path, target)  # killed between the renames: the previous output
        elif path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        cleaned.append(path)
    return cleaned


# Descriptors of the locks this process holds. A forked child (a render pool, a data
# loader worker) closes its copies: a lock lives as long as any copy, and an orphaned
# child of a killed writer would otherwise keep the target locked.
_HELD: set[int] = set()


def _close_held_in_child() -> None:
    for fd in _HELD:
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


os.register_at_fork(after_in_child=_close_held_in_child)


def _lock_path(target: Path) -> Path:
    return target.with_name(f".{target.name}.lock")


def _remove_unheld_lock(lock: Path) -> bool:
    """Remove a lock file nobody holds (its writer died); True if removed."""
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False  # held: a live writer (or flock unsupported)
    else:
        if _same_file(fd, lock):
            lock.unlink(missing_ok=True)
            return True
        return False
    finally:
        os.close(fd)


def _same_file(fd: int, path: Path) -> bool:
    try:
        found = os.stat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (found.st_dev, found.st_ino) == (mine.st_dev, mine.st_ino)


def _lock_holder(fd: int) -> str:
    """``pid N on HOST`` as the holder wrote it into the lock file."""
    for _ in range(20):  # the holder writes it just after taking the lock
        words = os.pread(fd, 256, 0).decode("utf-8", "replace").split()
        if len(words) == 2:
            return f"pid {words[0]} on {words[1]}"
        time.sleep(0.01)
    return "pid unknown"


def _open_lock(lock: Path) -> tuple[int, bool]:
    """The lock file's descriptor and whether it is writable: another user's lock file
    left by a dead writer is flocked read-only (flock needs no write access)."""
    try:
        return os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666 & ~_umask()), True
    except PermissionError:
        return os.open(lock, os.O_RDONLY | os.O_CLOEXEC), False


def _acquire(target: Path) -> int | None:
    """An exclusive lock on ``target``'s lock file: its descriptor, held until closed.

    None where the file system has no flock (some network file systems): the write
    goes ahead unlocked, as before locks existed."""
    lock = _lock_path(target)
    while True:
        fd, writable = _open_lock(lock)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _lock_holder(fd)
            os.close(fd)
            raise OutputError(
                f"{target}: another uwpose process ({holder}) is writing it; wait for it "
                "or choose another output"
            ) from None
        except OSError:
            os.close(fd)
            return None
        if _same_file(fd, lock):
            break
        os.close(fd)  # its previous holder removed it between our open and flock: again
    _HELD.add(fd)
    if not writable:
        return fd
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname() or 'localhost'}\n".encode())
    except BaseException:
        _release(fd, lock)
        raise
    return fd


def _release(fd: int | None, lock: Path) -> None:
    if fd is None:
        return
    if _same_file(fd, lock):
        lock.unlink(missing_ok=True)  # while still held: the next writer makes a new one
    _HELD.discard(fd)
    os.close(fd)


@contextlib.contextmanager
def _locked(target: Path) -> Iterator[None]:
    """Hold ``target``'s lock; a disk full while taking it names the target."""
    try:
        fd = _acquire(target)
    except OSError as exc:
        _reraise(exc, target)
        raise
    try:
        yield
    finally:
        _release(fd, _lock_path(target))


@contextlib.contextmanager
def exclusive(target: str | os.PathLike, what: str) -> Iterator[None]:
    """Hold ``target``'s writer lock for a whole job (a training run over its run_dir).

    The lock is the one every atomic write of ``target`` takes (``.NAME.lock`` beside
    it), so a second job, or a stage replacing the folder whole, is refused with an
    OutputError naming the holder while this one runs. ``what`` names the setting.
    """
    target = Path(target)
    check_output_target(target, what)
    _make_parent(target)
    with _locked(target):
        yield


def _full_error(exc: BaseException, target: Path) -> OutputError | None:
    """The OutputError naming ``target`` for a full file system; None for other errors."""
    if not isinstance(exc, OSError) or exc.errno not in _FULL_ERRNOS:
        return None
    reason = "disk full" if exc.errno == errno.ENOSPC else "disk quota exceeded"
    error = OutputError(
        f"{target}: no space left on its file system ({reason}) while writing it; nothing "
        "was replaced: free some space and run again"
    )
    error.errno = exc.errno  # an enclosing atomic_dir names its own target instead
    return error


def _size_mb(nbytes: float, rounding) -> int:
    return int(rounding(nbytes / _MB))


def require_space(target: str | os.PathLike, nbytes: int) -> None:
    """Before writing about ``nbytes`` into ``target``: refuse unless its file system has
    them free, with a margin (the previous output stays until the new one is complete,
    so both must fit)."""
    target = Path(target)
    ancestor = target.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    try:
        free = shutil.disk_usage(ancestor).free
    except OSError:
        return  # nothing to measure: the write itself reports a full disk
    if free < nbytes * (1 + SPACE_MARGIN_FRACTION) + SPACE_MARGIN_BYTES:
        raise OutputError(
            f"{target}: needs about {_size_mb(nbytes, math.ceil)} MB, "
            f"{_size_mb(free, math.floor)} MB free on that filesystem"
        )


def tree_size(path: str | os.PathLike, suffixes: tuple[str, ...] | None = None) -> int:
    """Bytes in the files under ``path`` (a file: its size) whose names end in one of
    ``suffixes`` (lower case; None: every file): what a copy of them needs."""
    path = Path(path)
    paths = [path] if path.is_file() else Path(path).rglob("*")
    total = 0
    for item in paths:
        if suffixes is None or item.suffix.lower() in suffixes:
            with contextlib.suppress(OSError):
                if item.is_file():
                    total += item.stat().st_size
    return total


def _writable_ancestor(path: Path) -> tuple[Path, bool]:
    """The nearest existing ancestor of ``path`` and whether a folder can be made in it."""
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    return ancestor, ancestor.is_dir() and os.access(ancestor, os.W_OK | os.X_OK)


def check_output_target(target: str | os.PathLike, what: str, directory: bool = True) -> None:
    """Before any work: ``target`` (replaced whole by atomic_dir / atomic_file) can be
    written. ``what`` names the setting in the message (``--out``, ``out_dir``)."""
    target = Path(target)
    if target.exists() and target.is_dir() != directory:
        kind = "is not a directory" if directory else "is a directory"
        raise OutputError(f"{what} {target}: exists and {kind}")
    ancestor, ok = _writable_ancestor(target)
    if not ok:
        raise OutputError(
            f"{what} {target}: cannot create it, {ancestor} is not a writable directory"
        )


def check_output_dir(folder: str | os.PathLike, what: str) -> None:
    """Before any work: files can be written into ``folder`` (made if missing)."""
    folder = Path(folder)
    if folder.exists():
        if not folder.is_dir():
            raise OutputError(f"{what} {folder}: exists and is not a directory")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise OutputError(f"{what} {folder}: is not a writable directory")
        return
    check_output_target(folder, what)


def _umask() -> int:
    """The process umask, read without setting it where Linux tells it (/proc), since
    os.umask would change it for every thread for a moment."""
    try:
        for line in Path("/proc/self/status").read_text(encoding="ascii").splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _make_parent(target: Path) -> None:
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _full_error(exc, target) or OutputError(
            f"cannot create output directory {parent}: {exc.strerror}"
        ) from exc
    if not os.access(parent, os.W_OK):
        raise OutputError(f"output directory {parent} is not writable")


def _temp_sibling(target: Path, *, directory: bool) -> Path:
    """A new temporary sibling of ``target``, once dead writers' leftovers are gone."""
    remove_stale_temps(target)
    prefix, parent = _temp_prefix(target), target.parent
    if directory:
        tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
        # mkdtemp makes it 0700; an output is for the group and others as the umask says
        # (a shared DVC cache, a colleague).
        tmp.chmod(0o777 & ~_umask())
        return tmp
    fd, name = tempfile.mkstemp(prefix=prefix, dir=parent)
    os.close(fd)
    return Path(name)


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2  # linux/fs.h
_UNSUPPORTED = (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP, errno.ENOTSUP)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one step (Linux renameat2 RENAME_EXCHANGE); False
    where the C library or the file system cannot."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.argtypes += [ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in _UNSUPPORTED:
        return False
    raise OSError(code, os.strerror(code), str(b))


def _replace(tmp: Path, target: Path) -> None:
    if target.is_dir() and not target.is_symlink():
        # rename() cannot replace a non-empty directory. Swapping the two leaves no moment
        # without a target; after the swap ``tmp`` holds the old output (a dead writer's
        # temporary if a kill comes before it is deleted).
        if _exchange(tmp, target):
            shutil.rmtree(tmp, ignore_errors=True)
            return
        # Without the swap: move the old one aside first (put back by the next writer
        # if a kill comes between the two renames).
        old = target.with_name(_temp_prefix(target, "old").rstrip("-"))
        os.replace(target, old)
        os.replace(tmp, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, target)


def _reraise(exc: BaseException, target: Path) -> None:
    full = _full_error(exc, target)
    if full is not None:
        raise full from exc


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary directory that replaces ``target`` only if the block succeeds."""
    target = Path(target)
    _make_parent(target)
    with _locked(target):
        try:
            tmp = _temp_sibling(target, directory=True)
        except OSError as exc:
            _reraise(exc, target)
            raise
        try:
            yield tmp
        except BaseException as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            _reraise(exc, target)
            raise
        _replace(tmp, target)


@contextlib.contextmanager
def atomic_file(target: str | os.PathLike, mode: str = "w") -> Iterator[Any]:
    """Open a temporary file that replaces ``target`` only if the block succeeds."""
    target = Path(target)
    _make_parent(target)
    with _locked(target):
        tmp = None
        try:
            tmp = _temp_sibling(target, directory=False)
            with open(tmp, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as handle:
                yield handle
        except BaseException as exc:
            if tmp is not None:
                tmp.unlink(missing_ok=True)
            _reraise(exc, target)
            raise
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it 0600
        _replace(tmp, target)


def write_json(path: str | os.PathLike, data: Any) -> None:
    with atomic_file(path) as handle:
        json.dump(data, handle, indent=2, sort_keys=False)
        handle.write("\n")


def read_json(path: str | os.PathLike) -> Any:
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as handle:
            return json.load(handle)
    except FileNotFoundError as exc:
        raise InputNotFoundError(f"{path}: file not found") from exc
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc


def read_yaml(path: str | os.PathLike) -> Any:
    """A YAML file the user gave (a DVC params file), its errors named as input errors."""
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InputNotFoundError(f"{path}: file not found") from exc
    except yaml.YAMLError as exc:
        reason = " ".join(str(exc).split())
        raise ConfigError(f"{path}: not valid YAML ({reason})") from None
