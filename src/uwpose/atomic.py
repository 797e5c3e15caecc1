"""Write outputs to a temporary path and rename them into place when complete.

Every stage writes through these helpers, so a failed or interrupted stage leaves
either the previous output or nothing, never a half-written one.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


class OutputError(OSError):
    """The output location cannot be written (an OSError: every verb reports it in one line)."""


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


def _temp_sibling(target: Path, *, directory: bool) -> Path:
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output directory {parent}: {exc.strerror}") from exc
    if not os.access(parent, os.W_OK):
        raise OutputError(f"output directory {parent} is not writable")
    remove_stale_temps(target)
    prefix = _temp_prefix(target)
    if directory:
        tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
        # mkdtemp makes it 0700; an output is for the group and others as the umask says
        # (a shared DVC cache, a colleague).
        tmp.chmod(0o777 & ~_umask())
        return tmp
    fd, name = tempfile.mkstemp(prefix=prefix, dir=parent)
    os.close(fd)
    return Path(name)


def _replace(tmp: Path, target: Path) -> None:
    if target.is_dir() and not target.is_symlink():
        # rename() cannot replace a non-empty directory: move the old one aside first.
        old = target.with_name(_temp_prefix(target, "old").rstrip("-"))
        os.replace(target, old)
        os.replace(tmp, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, target)


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary directory that replaces ``target`` only if the block succeeds."""
    target = Path(target)
    tmp = _temp_sibling(target, directory=True)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _replace(tmp, target)


@contextlib.contextmanager
def atomic_file(target: str | os.PathLike, mode: str = "w") -> Iterator[Any]:
    """Open a temporary file that replaces ``target`` only if the block succeeds."""
    target = Path(target)
    tmp = _temp_sibling(target, directory=False)
    try:
        with open(tmp, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as handle:
            yield handle
    except BaseException:
        tmp.unlink(missing_ok=True)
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
        raise FileNotFoundError(f"{path}: file not found") from exc
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
