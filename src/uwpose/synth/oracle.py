"""Oracle renders: a scenario's scene rendered exactly at the poses of a pose list.

``uwpose generate SCENARIO --poses FILE --out DIR`` builds the recording's scene, rig,
exposure and waters from the same settings as ``generate`` (so pass the same --frames,
--size, --seed, --water as the recording), then renders the left camera at every pose of
FILE into ``DIR/images/<id>.png`` with ``DIR/poses.csv`` beside them. A pose whose
timestamp is the stamp of a recorded frame (within a microsecond) is rendered in that
frame's water block and at its caustics time, as the recording was; any other pose in
the preset's water at the pass start. Renders are noise-free and without suspended
specks: they are the reference a synthesised view is measured against
(uwpose.synthesize.measure_quality), not another recording.

FILE: a CSV with columns ``px py pz qw qx qy qz`` and optionally ``id`` and
``timestamp`` (e.g. the views.csv-derived list of a synthesised dataset), or a TUM file
(``timestamp tx ty tz qx qy qz qw``). Poses are T_wc of the left optical frame.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from uwpose.atomic import atomic_dir, check_output_target
from uwpose.errors import ConfigError, InputError
from uwpose.geometry import canonical_quat, matrix_from_quat
from uwpose.synth.build import (
    make_renderer,
    make_rig,
    make_scene,
    particle_loads,
    pass_renderer,
    plan_passes,
    water_blocks,
    with_exposure,
)
from uwpose.synth.scene import SceneError
from uwpose.synth.settings import PASSES, resolve
from uwpose.trajectory_io import read_tum

POSE_COLUMNS = ("px", "py", "pz", "qw", "qx", "qy", "qz")
STAMP_TOLERANCE_NS = 1000


def read_pose_list(path: Path) -> tuple[list[str], np.ndarray | None, np.ndarray]:
    """ids, timestamps (s, or None) and (N, 7) poses of a CSV or TUM pose list."""
    if not path.is_file():
        raise InputError(f"--poses {path}: file not found")
    if path.suffix.lower() == ".csv":
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            header = reader.fieldnames or []
            missing = [c for c in POSE_COLUMNS if c not in header]
            if missing:
                raise InputError(
                    f"--poses {path}: missing column(s) {missing}; expected "
                    f"{list(POSE_COLUMNS)} and optionally id, timestamp"
                )
            rows = list(reader)
        try:
            poses = np.array([[float(r[c]) for c in POSE_COLUMNS] for r in rows]).reshape(-1, 7)
            stamps = (
                np.array([float(r["timestamp"]) for r in rows]) if "timestamp" in header else None
            )
        except ValueError as exc:
            raise InputError(f"--poses {path}: {exc}") from None
        ids = [r["id"] for r in rows] if "id" in header else [f"{i:06d}" for i in range(len(rows))]
    else:
        stamps, poses = read_tum(path)
        ids = [f"{i:06d}" for i in range(len(poses))]
    if not len(poses):
        raise InputError(f"--poses {path}: no poses")
    if len(set(ids)) != len(ids):
        raise InputError(f"--poses {path}, field 'id': ids repeat")
    try:
        poses[:, 3:] = canonical_quat(poses[:, 3:])
    except ValueError as exc:
        raise InputError(f"--poses {path}: {exc}") from None
    if not np.all(np.isfinite(poses)):
        raise InputError(f"--poses {path}: non-finite position")
    return ids, stamps, poses


def render_poses(
    scenario: str,
    poses_file: str | os.PathLike,
    out: str | os.PathLike,
    *,
    frames: int | None = None,
    seed: int | None = None,
    water: str | None = None,
    turbidity: float | None = None,
    size: str | tuple[int, int] | None = None,
    baseline: float | None = None,
    caustics: float | None = None,
    water_variation: float | None = None,
    log: Callable[[str], None] = lambda message: None,
) -> int:
    """Render every pose of ``poses_file`` into ``out`` (replaced atomically); returns the
    number of images."""
    out = Path(out)
    settings = resolve(
        scenario, frames, seed, water, turbidity, size, baseline, caustics, water_variation
    )
    ids, stamps, poses = read_pose_list(Path(poses_file))
    check_output_target(out, "--out")
    scene = make_scene(settings)
    rig = make_rig(settings)
    renderer = make_renderer(settings, scene, rig, settings.water)
    passes = plan_passes(settings)
    try:
        with_exposure(settings, renderer, passes)
    except SceneError as exc:
        raise ConfigError(
            f"scenario {scenario!r}: the trajectory leaves the scene ({exc})"
        ) from None
    loads = particle_loads(settings)
    by_load = {}  # one renderer per water load, built once
    log(
        f"oracle {scenario}: {len(ids)} poses at {settings.size[0]}x{settings.size[1]}, "
        f"water {settings.water_label}"
    )
    with atomic_dir(out) as tmp:
        (tmp / "images").mkdir()
        with open(tmp / "poses.csv", "w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(
                ["id", "timestamp", "image", *POSE_COLUMNS, "pass", "frame", "water_load"]
            )
            for i, ident in enumerate(ids):
                stamp = None if stamps is None else float(stamps[i])
                where = _recorded_frame(passes, stamp)
                if where is None:
                    chosen, time_s, name, frame, load = renderer, 0.0, "", "", 1.0
                else:
                    name, frame, time_s = where
                    block = int(water_blocks(len(passes[name][1]), len(loads[name]))[frame])
                    load = loads[name][block]
                    if load not in by_load:
                        by_load[load] = pass_renderer(settings, renderer, load)
                    chosen = by_load[load]
                p, q = poses[i, :3], poses[i, 3:]
                try:
                    rgb = chosen.render(matrix_from_quat(q), p, time_s, False, None)
                except SceneError as exc:
                    raise InputError(f"--poses {poses_file}: pose {ident!r} {exc}") from None
                rel = f"images/{ident}.png"
                cv2.imwrite(str(tmp / rel), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
                writer.writerow(
                    [
                        ident,
                        "" if stamp is None else f"{stamp:.9f}",
                        rel,
                        *map(repr, map(float, poses[i])),
                        name,
                        frame,
                        f"{load:.6f}",
                    ]
                )
    return len(ids)


def _recorded_frame(passes, stamp: float | None) -> tuple[str, int, float] | None:
    """(pass, frame, time in pass) of the recorded frame at ``stamp`` (s), if any."""
    if stamp is None:
        return None
    ns = int(round(stamp * 1e9))
    for name in PASSES:
        stamps = passes[name][1]
        k = int(np.clip(np.searchsorted(stamps, ns), 0, len(stamps) - 1))
        for j in (k - 1, k):
            if 0 <= j < len(stamps) and abs(int(stamps[j]) - ns) <= STAMP_TOLERANCE_NS:
                return name, j, (int(stamps[j]) - int(stamps[0])) / 1e9
    return None
