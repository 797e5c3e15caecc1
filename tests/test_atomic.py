"""uwpose.atomic: outputs replaced whole, leftovers of dead writers cleaned, modes per umask,
and output locations checked before any work."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from uwpose.atomic import (
    OutputError,
    atomic_dir,
    atomic_file,
    check_output_dir,
    check_output_target,
    remove_stale_temps,
    write_json,
)

HOST = socket.gethostname().replace("-", "_")


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


@pytest.fixture
def umask() -> Iterator:
    def set_mask(mask: int) -> None:
        os.umask(mask)

    old = os.umask(0o022)
    os.umask(old)
    yield set_mask
    os.umask(old)


def test_temporaries_name_their_writer(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    with atomic_file(target) as handle:
        lock, tmp = sorted(p.name for p in tmp_path.iterdir())
        assert tmp.startswith(f".out.json.tmp-{HOST}-{os.getpid()}-")
        assert lock == ".out.json.lock"
        assert (tmp_path / lock).read_text() == f"{os.getpid()} {socket.gethostname()}\n"
        handle.write("{}")
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_a_writer_removes_dead_writers_temporaries_only(tmp_path: Path) -> None:
    target = tmp_path / "summary.json"
    dead = tmp_path / f".summary.json.tmp-{HOST}-{dead_pid()}-abc123_x"
    dead.write_text("half")
    dead_dir = tmp_path / f".summary.json.tmp-{HOST}-{dead_pid()}-dir0000x"
    (dead_dir / "inner").mkdir(parents=True)
    alive = tmp_path / f".summary.json.tmp-{HOST}-{os.getppid()}-zzz999zz"  # our parent lives
    alive.write_text("in progress")
    remote = tmp_path / f".summary.json.tmp-otherhost-{dead_pid()}-qqq111qq"  # shared disk
    remote.write_text("someone else's")
    older = tmp_path / ".summary.json.tmp-a1b2c3d4"  # an older release: no pid to check
    older.write_text("unknown")
    neighbour = tmp_path / f".other.json.tmp-{HOST}-{dead_pid()}-abc123_x"  # another target
    neighbour.write_text("not ours")
    write_json(target, {"a": 1})
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(p.name for p in (target, alive, remote, older, neighbour))


def test_a_replacement_killed_between_its_renames_is_put_back(tmp_path: Path) -> None:
    target = tmp_path / "dataset"
    old = tmp_path / f".dataset.old-{HOST}-{dead_pid()}"
    old.mkdir()
    (old / "manifest.csv").write_text("previous\n")
    assert remove_stale_temps(target) == [old]
    assert (target / "manifest.csv").read_text() == "previous\n" and not old.exists()


@pytest.mark.parametrize(("mask", "folder", "file"), [(0o022, 0o755, 0o644), (0o027, 0o750, 0o640)])
def test_outputs_get_the_umask_mode(umask, mask: int, folder: int, file: int, tmp_path) -> None:
    umask(mask)
    with atomic_dir(tmp_path / "out") as tmp:
        (tmp / "a.txt").write_text("a")
    write_json(tmp_path / "out" / "b.json", {})
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == folder
    assert stat.S_IMODE((tmp_path / "out" / "b.json").stat().st_mode) == file


def test_output_locations_are_checked_without_creating_anything(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(OutputError) as info:
        check_output_target(blocker / "sub" / "out", "--out")
    assert str(info.value) == (
        f"--out {blocker / 'sub' / 'out'}: cannot create it, {blocker} is not a writable directory"
    )
    with pytest.raises(OutputError, match="exists and is not a directory$"):
        check_output_target(blocker, "--out")
    with pytest.raises(OutputError, match="exists and is a directory$"):
        check_output_target(tmp_path, "--out", directory=False)
    with pytest.raises(OutputError, match="exists and is not a directory$"):
        check_output_dir(blocker, "run_dir")
    check_output_target(tmp_path / "new" / "deeper" / "out", "--out")
    check_output_dir(tmp_path / "run", "run_dir")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    assert isinstance(info.value, OSError)  # every verb's error path reports OSErrors


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folders_are_refused(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="is not a writable directory"):
            check_output_dir(locked, "run_dir")
        with pytest.raises(OutputError, match="is not a writable directory"):
            check_output_target(locked / "out", "--out")
    finally:
        locked.chmod(0o755)


@pytest.mark.parametrize(
    ("verb", "args"),
    [
        ("ingest", ["{src}"]),
        ("augment", ["{src}"]),
        ("synthesize", ["{src}"]),
        ("normalise", ["{src}"]),
        ("predict", ["--checkpoint", "{src}/model.ckpt", "{src}"]),
        ("export", ["--checkpoint", "{src}/model.ckpt", "--format", "onnx"]),
    ],
)
def test_verbs_refuse_an_unwritable_output_before_any_work(
    verb: str, args: list[str], tmp_path: Path, capsys
) -> None:
    """Checked before the input is read: the input here is not even valid."""
    from uwpose.cli import main

    source = tmp_path / "source"
    source.mkdir()
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    out = blocker / "out"
    argv = [verb, *(a.format(src=source) for a in args), "--out", str(out)]
    assert main(argv) == 2
    assert capsys.readouterr().err == (
        f"uwpose {verb}: error: --out {out}: cannot create it, {blocker} is not a writable "
        "directory\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "source"]
