"""uwpose.atomic under hostile conditions: a full disk (before and during a write) and
two writers of one target. The disk is never really filled: ``shutil.disk_usage`` is
replaced for the check before a write, and an ENOSPC / EDQUOT OSError is raised inside
the writer for a disk that fills during one."""

from __future__ import annotations

import errno
import hashlib
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import uwpose.normalise
from uwpose.atomic import OutputError, atomic_dir, atomic_file, require_space, write_json
from uwpose.cli import main
from uwpose.models.checkpoint_io import AtomicCheckpointIO
from uwpose.normalise import normalise_dataset

MB = 10**6


def free_space(monkeypatch, free_bytes: int) -> None:
    """Every file system reports ``free_bytes`` free."""
    monkeypatch.setattr(
        shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(10**12, 0, free_bytes)
    )


def disk_full(code: int = errno.ENOSPC) -> OSError:
    return OSError(code, os.strerror(code))


def tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (hidden ones too) and its checksum."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def full_message(target: Path, reason: str = "disk full") -> str:
    return (
        f"{target}: no space left on its file system ({reason}) while writing it; nothing was "
        "replaced: free some space and run again"
    )


# --- free space checked before large writes -----------------------------------------------


def test_require_space_refuses_with_the_sizes_and_wants_a_margin(tmp_path, monkeypatch) -> None:
    free_space(monkeypatch, 50 * MB)
    require_space(tmp_path / "new" / "out", 30 * MB)  # a missing folder: its ancestor's disk
    with pytest.raises(OutputError) as info:
        require_space(tmp_path / "out", 48 * MB)  # fits, but not with the margin
    assert (
        str(info.value) == f"{tmp_path / 'out'}: needs about 48 MB, 50 MB free on that filesystem"
    )
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("verb", ["normalise", "augment"])
def test_verbs_refuse_a_disk_too_small_before_writing(
    verb, toy_dataset, tmp_path, monkeypatch, capsys
) -> None:
    source = toy_dataset()
    out = tmp_path / "out"
    # normalise --size 256: 12 images x 256 x 256 x 3 bytes; augment: the image folders.
    needed = (
        12 * 256 * 256 * 3
        if verb == "normalise"
        else sum(p.stat().st_size for p in (source / "images").rglob("*") if p.is_file())
    )
    free_space(monkeypatch, 2 * MB)
    extra = ["--size", "256"] if verb == "normalise" else []
    assert main([verb, str(source), "--out", str(out), *extra]) == 2
    assert capsys.readouterr().err == (
        f"uwpose {verb}: error: {out}: needs about {-(-needed // MB)} MB, 2 MB free on that "
        "filesystem\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["toy"]


def test_a_checkpoint_is_refused_before_writing_when_it_cannot_fit(tmp_path, monkeypatch) -> None:
    path = tmp_path / "last.ckpt"
    path.write_bytes(b"previous")
    free_space(monkeypatch, 20 * MB)
    weights = {
        "state_dict": {"w": torch.zeros(2_000_000)},
        "optimizer_states": [{"m": torch.zeros(2_000_000)}],
    }
    with pytest.raises(OutputError, match=re.escape(f"{path}: needs about 16 MB, 20 MB free")):
        AtomicCheckpointIO().save_checkpoint(weights, path)  # 16 MB of tensors, 20 free
    assert path.read_bytes() == b"previous" and sorted(tmp_path.iterdir()) == [path]


# --- a disk that fills during the write ------------------------------------------------------


def test_normalise_into_a_disk_that_fills_keeps_the_previous_output(
    toy_dataset, tmp_path, monkeypatch, capsys
) -> None:
    source = toy_dataset()
    out = tmp_path / "norm"
    normalise_dataset(source, out, size=16)
    before = tree(tmp_path)
    write = uwpose.normalise._write_images

    def fills_up(path, images, count, size):
        write(path, images, count, size)
        if path.parent.name == "val":
            raise disk_full()

    monkeypatch.setattr(uwpose.normalise, "_write_images", fills_up)
    assert main(["normalise", str(source), "--out", str(out), "--size", "16"]) == 2
    last = capsys.readouterr().err.splitlines()[-1]  # after tqdm's progress bars
    assert last == f"uwpose normalise: error: {full_message(out)}"
    assert tree(tmp_path) == before  # no temporary, no lock file, the previous output


def test_normalise_preallocates_so_a_full_disk_fails_before_decoding(
    toy_dataset, tmp_path, monkeypatch
) -> None:
    source = toy_dataset()

    def no_room(fd, offset, length):
        raise disk_full()

    monkeypatch.setattr(os, "posix_fallocate", no_room)
    monkeypatch.setattr(uwpose.normalise, "_read_resized", lambda *a: pytest.fail("decoded"))
    with pytest.raises(OutputError, match=re.escape(full_message(tmp_path / "norm"))):
        normalise_dataset(source, tmp_path / "norm", size=16, workers=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["toy"]


@pytest.mark.parametrize(
    ("code", "reason"), [(errno.ENOSPC, "disk full"), (errno.EDQUOT, "disk quota exceeded")]
)
def test_a_full_disk_in_any_atomic_write_names_the_target(tmp_path, code, reason) -> None:
    target = tmp_path / "out.json"
    write_json(target, {"previous": True})
    with pytest.raises(OutputError) as info, atomic_file(target) as handle:
        handle.write("{")
        raise disk_full(code)
    assert str(info.value) == full_message(target, reason) and info.value.errno == code
    assert isinstance(info.value.__cause__, OSError)
    # nested: a file of a folder being written names the folder, the user's output
    folder = tmp_path / "dataset"
    with pytest.raises(OutputError, match=f"^{re.escape(full_message(folder, reason))}$"):  # noqa: SIM117
        with atomic_dir(folder) as tmp, atomic_file(tmp / "manifest.csv"):
            raise disk_full(code)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]
    assert target.read_text() == '{\n  "previous": true\n}\n'


def test_a_checkpoint_save_into_a_full_disk_keeps_the_previous_one(tmp_path, monkeypatch) -> None:
    path = tmp_path / "last.ckpt"
    path.write_bytes(b"previous")

    def fails(obj, handle):
        handle.write(b"partial")
        raise disk_full()

    monkeypatch.setattr(torch, "save", fails)
    with pytest.raises(OutputError, match=f"^{re.escape(full_message(path))}$"):
        AtomicCheckpointIO().save_checkpoint({"w": torch.zeros(4)}, path)
    assert path.read_bytes() == b"previous" and sorted(tmp_path.iterdir()) == [path]


# --- two writers of one target ---------------------------------------------------------------

HOLDER = """
import sys, time
from pathlib import Path
from uwpose.atomic import atomic_dir
target, ready, go = (Path(a) for a in sys.argv[1:])
with atomic_dir(target) as tmp:
    (tmp / "who").write_text("first")
    ready.write_text("")
    while not go.exists():
        time.sleep(0.02)
"""


def wait_for(path: Path, child: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert child.poll() is None, child.communicate()
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.02)


def test_a_second_writer_of_a_target_is_refused_until_the_first_is_done(tmp_path) -> None:
    target, ready, go = tmp_path / "out" / "dataset", tmp_path / "ready", tmp_path / "go"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    child = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(target), str(ready), str(go)], env=env
    )
    try:
        wait_for(ready, child)
        with pytest.raises(OutputError) as info, atomic_dir(target) as tmp:
            (tmp / "who").write_text("second")
        assert str(info.value) == (
            f"{target}: another uwpose process (pid {child.pid} on {socket.gethostname()}) is "
            "writing it; wait for it or choose another output"
        )
    finally:
        go.write_text("")
        assert child.wait(timeout=60) == 0
    assert (target / "who").read_text() == "first"  # the refused writer discarded nothing
    with atomic_dir(target) as tmp:
        (tmp / "who").write_text("third")
    assert (target / "who").read_text() == "third"
    assert sorted(p.name for p in target.parent.iterdir()) == ["dataset"]  # no lock file left


def test_a_dead_writers_lock_file_does_not_block(tmp_path) -> None:
    target = tmp_path / "summary.json"
    (tmp_path / ".summary.json.lock").write_text("999999 otherhost\n")  # nobody holds it
    write_json(target, {"a": 1})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_a_folder_is_replaced_without_a_moment_missing(tmp_path, monkeypatch) -> None:
    """The swap (renameat2 RENAME_EXCHANGE) is used where the kernel has it; without it the
    two renames still end with the new folder and no leftover."""
    import uwpose.atomic

    target = tmp_path / "out"
    for exchange in (True, False):
        with atomic_dir(target) as tmp:
            (tmp / "a.txt").write_text("old")
        renames: list[tuple[str, str]] = []

        def counted(a, b, renames=renames, real=os.replace):
            renames.append((a, b))
            real(a, b)

        monkeypatch.setattr(os, "replace", counted)
        if not exchange:
            monkeypatch.setattr(uwpose.atomic, "_exchange", lambda a, b: False)
        with atomic_dir(target) as tmp:
            (tmp / "a.txt").write_text("new")
        monkeypatch.undo()
        assert (target / "a.txt").read_text() == "new"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
        assert len(renames) == (0 if exchange else 2)


def test_train_refuses_a_run_dir_without_room_for_its_checkpoints(
    toy_dataset, tmp_path, monkeypatch
) -> None:
    from conftest import tiny_cfg
    from uwpose.train import prepare

    normalised = normalise_dataset(toy_dataset(), tmp_path / "norm", size=40).root
    free_space(monkeypatch, 1 * MB)
    run_dir = tmp_path / "run"
    with pytest.raises(OutputError) as info:
        prepare(tiny_cfg(normalised, "toy", run_dir, "threads=1"))
    # ResNet-18: about 45 MB of weights; best.ckpt once, last.ckpt about three times.
    match = re.fullmatch(
        rf"{re.escape(str(run_dir / 'last.ckpt'))}: needs about (\d+) MB, 1 MB free on that "
        "filesystem",
        str(info.value),
    )
    assert match and 150 < int(match.group(1)) < 220, str(info.value)
    assert not run_dir.exists() or not any(run_dir.iterdir())


ORPHAN = """
import os, signal, sys, time
from pathlib import Path
from uwpose.atomic import atomic_file
forked = Path(sys.argv[2])
with atomic_file(Path(sys.argv[1])) as handle:
    if os.fork() == 0:  # a render pool or data loader worker: outlives its killed parent
        forked.write_text("")  # past the fork handlers
        time.sleep(10.0)
        os._exit(0)
    while not forked.exists():
        time.sleep(0.01)
    os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_writers_orphaned_child_does_not_keep_the_lock(tmp_path) -> None:
    target = tmp_path / "out.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    forked = tmp_path / "forked"
    command = [sys.executable, "-c", ORPHAN, str(target), str(forked)]
    done = subprocess.run(command, env=env, timeout=120)
    forked.unlink()
    assert done.returncode == -9 and (tmp_path / ".out.json.lock").exists()
    write_json(target, {"again": True})  # refused while the orphan held the lock
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


RUN_HOLDER = """
import sys, time
from pathlib import Path
from uwpose.atomic import exclusive
run_dir, ready, go = (Path(a) for a in sys.argv[1:])
with exclusive(run_dir, "run_dir"):
    ready.write_text("")
    while not go.exists():
        time.sleep(0.02)
"""


def test_a_training_run_holds_its_run_dir_from_start_to_end(toy_dataset, tmp_path) -> None:
    """A second `uwpose train` into a run_dir being trained is refused before any work,
    and a finished run leaves no lock file beside its run_dir."""
    from conftest import tiny_cfg
    from uwpose.train import run_train

    normalised = normalise_dataset(toy_dataset(), tmp_path / "norm", size=40).root
    run_dir, ready, go = tmp_path / "models" / "run", tmp_path / "ready", tmp_path / "go"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    child = subprocess.Popen(
        [sys.executable, "-c", RUN_HOLDER, str(run_dir), str(ready), str(go)], env=env
    )
    try:
        wait_for(ready, child)
        with pytest.raises(OutputError) as info:
            run_train(tiny_cfg(normalised, "toy", run_dir, "threads=1"))
        assert str(info.value) == (
            f"{run_dir}: another uwpose process (pid {child.pid} on {socket.gethostname()}) is "
            "writing it; wait for it or choose another output"
        )
        assert not run_dir.exists()
    finally:
        go.write_text("")
        assert child.wait(timeout=60) == 0
    summary = run_train(tiny_cfg(normalised, "toy", run_dir, "threads=1"))
    assert summary["checkpoint"] == "best.ckpt"
    assert sorted(p.name for p in run_dir.parent.iterdir()) == ["run"]
