"""Raw recording -> dataset directory: read, synchronise, pair, split, carve val, write.

Everything is written inside ``uwpose.atomic.atomic_dir``: the reader places images
in the staging directory as it streams them, frames dropped later are deleted there,
and the directory replaces ``out`` only once the manifest validated. Any error leaves
``out`` as it was.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from uwpose import __version__
from uwpose.atomic import atomic_dir, check_output_target, require_space, tree_size
from uwpose.config import portable_path
from uwpose.dataset import (
    MANIFEST_NAME,
    METADATA_NAME,
    SPLITS,
    Manifest,
    SensorTable,
    base_metadata,
    write_dataset,
)
from uwpose.errors import ConfigError, RecordingError
from uwpose.geometry import Pose, compose_arrays
from uwpose.ingest import splits as splitting
from uwpose.ingest.calib import pose_dict, pose_from_config, read_camchain, read_kalibr_imucam
from uwpose.ingest.config import config_path, load_config, plain
from uwpose.ingest.formats import detect_format, load_reader
from uwpose.ingest.model import Calibration, PoseTrack, RawSequence, Recording
from uwpose.ingest.sink import IMAGE_SUFFIXES, ImageSink
from uwpose.ingest.summary import IngestSummary, SequenceSummary, offset_stats
from uwpose.ingest.sync import NO_PAIR, pair_stereo, synchronise


def ingest(
    source: str | Path,
    out: str | Path,
    fmt: str | None = None,
    config: str | Path | Mapping[str, Any] | None = None,
    overrides: Sequence[str] = (),
) -> IngestSummary:
    """Ingest ``source`` into the dataset directory ``out``; see conf/ingest/default.yaml."""
    source, out = Path(source).expanduser(), Path(out).expanduser()
    if not source.exists():
        raise RecordingError(f"{source}: source not found")
    check_output_target(out, "--out")  # before reading a frame
    cfg = load_config(source, config, overrides)
    carving = splitting.val_carving(cfg.splits.val_from_train)  # fail before reading
    name = fmt or cfg.format
    name = detect_format(source, cfg) if name == "auto" else name
    reader = load_reader(name)
    _check_out(source, out)
    # A folder format's image files are copied as they are; a bag's images are not
    # known before reading it (a full disk while writing them is still named).
    require_space(out, tree_size(source, IMAGE_SUFFIXES) if source.is_dir() else 0)
    with atomic_dir(out) as tmp, ImageSink(tmp, int(cfg.workers)) as sink:
        recording = reader.read(source, cfg, sink)
        sink.flush()
        summary = IngestSummary(out=out, format=name, sequences=[])
        manifest = _assemble(recording, cfg, sink, summary, carving)
        calibration = _calibration(recording.calibration, cfg, source, sink, summary)
        tables, sensor_section = _sensors(recording, cfg, source)
        summary.sensors = {seq: {k: len(t) for k, t in by.items()} for seq, by in tables.items()}
        metadata = _metadata(source, out, name, cfg, recording, calibration, summary)
        if tables:
            metadata["sensors"] = sensor_section
        write_dataset(tmp, manifest, metadata, tables)
    return summary


def _check_out(source: Path, out: Path) -> None:
    """Refuse an --out whose replacement would destroy the source or unrelated files."""
    src, dst = source.resolve(), out.resolve()
    if src == dst or src.is_relative_to(dst):
        raise ConfigError(f"--out {out}: would replace the source {source}; choose another folder")
    if dst.exists():
        is_dataset = (dst / MANIFEST_NAME).exists() or (dst / METADATA_NAME).exists()
        if not dst.is_dir() or (any(dst.iterdir()) and not is_dataset):
            raise ConfigError(
                f"--out {out}: exists and is not a dataset directory; refusing to replace it"
            )


# --- per sequence -----------------------------------------------------------------------


def _camera_track(seq: RawSequence) -> PoseTrack:
    """Poses of the left camera: T_wc = T_wb * T_bc where the track is of a body."""
    track = seq.poses
    assert track is not None
    if seq.body_camera is None:
        return track
    positions, quats = compose_arrays(track.positions, track.quaternions, seq.body_camera)
    return PoseTrack(track.stamps_ns, positions, quats, track.frame_id, track.child_frame_id)


def _poses(
    seq: RawSequence, cfg: DictConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any, str]:
    """(positions, quaternions, drop reasons, offsets, method) per left frame."""
    n = len(seq.left)
    if seq.frame_positions is not None:
        reasons = np.full(n, "", dtype=object)
        return seq.frame_positions, seq.frame_quaternions, reasons, None, "per-image poses"
    query = seq.left.stamps_ns + int(round(float(cfg.sync.time_offset) * 1e9))
    s = cfg.sync
    result = synchronise(query, _camera_track(seq), s.method, float(s.tolerance), s.max_gap)
    matched = int(np.sum(result.keep))
    if matched < float(s.min_matched) * n:
        o = offset_stats(result.offsets_s) or {}
        limit = (
            f"tolerance {s.tolerance} s"
            if result.method == "nearest"
            else f"max_gap {s.max_gap if s.max_gap is not None else '2.5 pose periods'}"
        )
        raise RecordingError(
            f"{seq.pose_source}: only {matched} of {n} images have a pose ({result.method}, "
            f"{limit}); image - nearest pose stamp: median {o['median']:+.3f} s, min "
            f"{o['min']:+.3f} s, max {o['max']:+.3f} s. Check the pose topic, "
            "sync.time_offset and sync.tolerance"
        )
    return (
        result.positions,
        result.quaternions,
        result.reasons.copy(),
        result.offsets_s,
        result.method,
    )


@dataclass
class _Labels:
    """One sequence's frames before writing: pose, stereo pair, split, drop reason."""

    positions: np.ndarray
    quats: np.ndarray
    reasons: np.ndarray  # '' = kept
    offsets: Any
    sync: str
    matched: int
    pairs: np.ndarray
    split: np.ndarray


def _label(seq: RawSequence, cfg: DictConfig, split_method: str) -> _Labels:
    left = seq.left
    positions, quats, reasons, offsets, method = _poses(seq, cfg)
    matched = int(np.sum(reasons == ""))
    pairs = np.full(len(left), -1, dtype=np.int64)
    if seq.right is not None:
        pairs = pair_stereo(
            left.stamps_ns, seq.right.stamps_ns, cfg.stereo.pairing, cfg.stereo.tolerance
        )
        if cfg.stereo.require:
            reasons[(reasons == "") & (pairs < 0)] = NO_PAIR
    split, split_reasons = splitting.assign(
        split_method, cfg.splits, seq.name, left.stamps_ns * 1e-9, seq.native_splits
    )
    reasons = np.where((reasons == "") & (split_reasons != ""), split_reasons, reasons)
    split = np.array(split, dtype=object)  # a copy: carving val edits it in place
    return _Labels(positions, quats, reasons, offsets, method, matched, pairs, split)


def _finish(seq: RawSequence, labels: _Labels, sink: ImageSink) -> tuple[Manifest, SequenceSummary]:
    left = seq.left
    keep = labels.reasons == ""
    stereo = _place_files(seq, sink, keep, labels.pairs)
    ids = np.array([Path(p).stem for p in left.paths], dtype=object)
    part = Manifest(
        ids=ids[keep],
        timestamps=left.stamps_ns[keep] * 1e-9,
        cameras=np.full(int(keep.sum()), "left", dtype=object),
        images=np.array(left.paths, dtype=object)[keep],
        positions=labels.positions[keep],
        quaternions=labels.quats[keep],
        splits=labels.split[keep],
        sequences=np.full(int(keep.sum()), seq.name, dtype=object),
        stereo_images=stereo[keep],
    )
    summary = SequenceSummary(
        name=seq.name,
        source=seq.source,
        sync=labels.sync,
        read=len(left),
        matched=labels.matched,
        kept=int(keep.sum()),
        dropped=dict(Counter(r for r in labels.reasons if r)),
        splits={s: int(np.sum(part.splits == s)) for s in SPLITS},
        offsets_s=labels.offsets,
        right_read=len(seq.right) if seq.right is not None else 0,
        paired=int(np.sum(stereo[keep] != "")),
    )
    return part, summary


def _place_files(
    seq: RawSequence, sink: ImageSink, keep: np.ndarray, pairs: np.ndarray
) -> np.ndarray:
    """Delete images of dropped frames; name each kept right image after its left frame."""
    for i in np.flatnonzero(~keep):
        sink.remove(seq.left.paths[i])
    stereo = np.full(len(seq.left), "", dtype=object)
    if seq.right is None:
        return stereo
    used = np.zeros(len(seq.right), dtype=bool)
    for i in np.flatnonzero(keep & (pairs >= 0)):
        j = int(pairs[i])
        used[j] = True
        stereo[i] = sink.rename(seq.right.paths[j], Path(seq.left.paths[i]).stem)
    for j in np.flatnonzero(~used):
        sink.remove(seq.right.paths[j])
    return stereo


def _assemble(
    recording: Recording,
    cfg: DictConfig,
    sink: ImageSink,
    summary: IngestSummary,
    carving: splitting.ValCarving,
) -> Manifest:
    names = [s.name for s in recording.sequences]
    if len(set(names)) != len(names):
        raise RecordingError(f"sequence names must be unique, got {names}")
    has_native = all(s.native_splits is not None for s in recording.sequences)
    method = splitting.resolve_method(cfg.splits, names, has_native)
    labels = [_label(seq, cfg, method) for seq in recording.sequences]
    summary.val_from_train = _carve_val(recording.sequences, labels, carving, method)
    parts = []
    for seq, seq_labels in zip(recording.sequences, labels, strict=True):
        part, seq_summary = _finish(seq, seq_labels, sink)
        parts.append(part)
        summary.sequences.append(seq_summary)
    manifest = Manifest.concatenate(parts)
    if not len(manifest):
        raise RecordingError("no frame survived synchronisation and splitting; nothing to write")
    if not np.any(manifest.splits == "val"):
        summary.warnings.append(_no_val_warning(summary.val_from_train))
    return manifest


def _carve_val(
    sequences: list[RawSequence],
    labels: list[_Labels],
    carving: splitting.ValCarving,
    method: str,
) -> dict[str, Any]:
    """Carve val from the training sequences when wanted; what was done, for provenance."""
    has_val = any(np.any((lab.split == "val") & (lab.reasons == "")) for lab in labels)
    record: dict[str, Any] = {**carving.as_dict(), "applied": carving.wanted(has_val)}
    if not record["applied"]:
        off = carving.enabled is False
        record["why"] = (
            f"{splitting.VAL_KEY}.enabled is false" if off else "the splits give val rows"
        )
        return record
    record["why"] = (
        f"{splitting.VAL_KEY}.enabled is true"
        if carving.enabled is True
        else f"splits.method {method} gives no val rows"
    )
    record["sequences"] = {}
    for seq, lab in zip(sequences, labels, strict=True):
        if (done := _carve_sequence(seq, lab, carving)) is not None:
            record["sequences"][seq.name] = done
    record["val"] = sum(s["val"] for s in record["sequences"].values())
    return record


def _carve_sequence(
    seq: RawSequence, lab: _Labels, carving: splitting.ValCarving
) -> dict[str, Any] | None:
    """Move blocks of the kept train frames to val in place; None without train frames."""
    train = np.flatnonzero((lab.split == "train") & (lab.reasons == ""))
    if not len(train):
        return None
    carve = splitting.carve_val(seq.left.stamps_ns[train] * 1e-9, carving)
    lab.split[train[carve.val]] = "val"
    lab.reasons[train[carve.guard]] = splitting.SPLIT_GUARD
    done = {
        "axis": carve.axis,
        "val": int(carve.val.sum()),
        "guard_dropped": int(carve.guard.sum()),
    }
    if carve.skipped:
        done["skipped"] = carve.skipped
    return done


def _no_val_warning(record: dict[str, Any]) -> str:
    """Why the dataset has no val rows and what to change (training needs them)."""
    key = splitting.VAL_KEY
    if not record["applied"]:
        why = f"{key}.enabled is false; set it to auto"
    elif not record["sequences"]:
        why = "no sequence has train frames to carve val from"
    else:
        why = (
            f"{key} carved none (each sequence's reason: metadata.json provenance.summary."
            f"val_from_train); lower {key}.guard or {key}.blocks"
        )
    return (
        f"no 'val' rows, which `uwpose train` needs: {why}, or give val sequences "
        "(splits.names) or val time ranges (splits.method time / fraction)"
    )


# --- calibration and metadata ------------------------------------------------------------


def _calibration(
    found: Calibration, cfg: DictConfig, source: Path, sink: ImageSink, summary: IngestSummary
) -> Calibration:
    """The reader's calibration, overridden by a camchain, then by explicit config values."""
    calib = Calibration(dict(found.cameras), found.T_lr, found.source)
    if (path := config_path(source, cfg.calibration)) is not None:
        calib = read_camchain(path)
    for side, camera in (plain(cfg.cameras) or {}).items():
        calib.cameras[side] = dict(camera)
        calib.source += f"; cameras.{side} from config"
    if cfg.T_lr is not None:
        calib.T_lr = pose_from_config(plain(cfg.T_lr), "T_lr")
    for side, (width, height) in sink.sizes.items():
        camera = calib.cameras.setdefault(
            side, {"width": width, "height": height, "K": None, "distortion": []}
        )
        if (camera.get("width"), camera.get("height")) != (width, height):
            summary.warnings.append(
                f"{side} images are {width}x{height} but the calibration says "
                f"{camera.get('width')}x{camera.get('height')}"
            )
    return calib


def _metadata(
    source: Path,
    out: Path,
    fmt: str,
    cfg: DictConfig,
    recording: Recording,
    calib: Calibration,
    summary: IngestSummary,
) -> dict[str, Any]:
    world = {
        "name": cfg.world_frame.name or recording.world_frame or "world",
        "description": cfg.world_frame.description or "",
    }
    provenance = {
        "source": portable_path(source),  # not the clone's absolute path
        "format": fmt,
        "tool": "uwpose ingest",
        "tool_version": __version__,
        "calibration_source": calib.source,
        **recording.provenance,
        "settings": plain(cfg),
        "summary": summary.as_dict(),
    }
    return base_metadata(
        cfg.name or out.name,
        world_frame=world,
        cameras=calib.cameras,
        T_lr=pose_dict(calib.T_lr),
        provenance=provenance,
    )


# --- vehicle sensors ---------------------------------------------------------------------

# Which extrinsic each sensor needs (body = the IMU frame); the pressure sensor's is optional:
# its table is a world height, whatever its lever arm.
NEEDED_EXTRINSICS = {"imu": "T_body_camera", "dvl": "T_body_dvl"}
EXTRINSIC_KEYS = ("T_body_camera", "T_body_depth", "T_body_dvl")


def _sensors(
    recording: Recording, cfg: DictConfig, source: Path
) -> tuple[dict[str, dict[str, SensorTable]], dict[str, Any]]:
    """Sensor tables per sequence (pressure converted to height) and their metadata."""
    pressure = cfg.sensors.pressure
    per_metre = float(pressure.water_density) * float(pressure.gravity)
    if not per_metre > 0:
        raise ConfigError(
            f"sensors.pressure: water_density x gravity must be positive, got {per_metre}"
        )
    tables: dict[str, dict[str, SensorTable]] = {}
    sources: dict[str, dict[str, str]] = {}
    frame_ids: dict[str, str] = {}
    for seq in recording.sequences:
        for kind, stream in seq.sensors.items():
            values = stream.values
            if kind == "depth":  # z = surface_z - (P - P_surface) / (rho g)
                values = (
                    float(pressure.surface_z)
                    - (values - float(pressure.surface_pressure)) / per_metre
                )
            tables.setdefault(seq.name, {})[kind] = SensorTable(kind, stream.stamps_ns, values)
            sources.setdefault(seq.name, {})[kind] = stream.where
            frame_ids.setdefault(kind, stream.frame_id)
    if not tables:
        return {}, {}
    kinds = {kind for by_kind in tables.values() for kind in by_kind}
    extrinsics = _sensor_extrinsics(recording, cfg, source, kinds)
    section = {
        "body_frame": (
            f"{frame_ids['imu']!r}: the IMU's frame, rigidly on the camera rig"
            if "imu" in frame_ids
            else "none: no IMU"
        ),
        "gravity": f"g_W = (0, 0, -{float(pressure.gravity)}) m/s^2 in the world frame (z up)",
        "frame_ids": frame_ids,
        "extrinsics": {key: pose_dict(extrinsics.get(key)) for key in EXTRINSIC_KEYS},
        "pressure": {
            **plain(pressure),
            "formula": "z = surface_z - (P - surface_pressure) / (water_density * gravity)",
        },
        "sources": sources,
    }
    return tables, section


def _sensor_extrinsics(
    recording: Recording, cfg: DictConfig, source: Path, kinds: set[str]
) -> dict[str, Pose]:
    """Each extrinsic from the config, else (T_body_camera) the Kalibr file, else the
    recording, which must give the same one in every sequence."""
    found: dict[str, Pose] = {}
    for key in EXTRINSIC_KEYS:
        configured = pose_from_config(plain(cfg.sensors[key]), f"sensors.{key}")
        if configured is not None:
            found[key] = configured
            continue
        if key == "T_body_camera" and (path := config_path(source, cfg.sensors.kalibr)):
            found[key] = read_kalibr_imucam(path)
            continue
        poses = [
            (s.name, s.sensor_extrinsics[key])
            for s in recording.sequences
            if key in s.sensor_extrinsics
        ]
        if poses:
            first_name, first = poses[0]
            for name, pose in poses[1:]:
                if not np.allclose(pose.as_matrix(), first.as_matrix(), atol=1e-9):
                    raise RecordingError(
                        f"{source}: sequence {name!r} gives another {key} than {first_name!r}; "
                        f"set sensors.{key}"
                    )
            found[key] = first
    for kind, key in NEEDED_EXTRINSICS.items():
        if kind in kinds and key not in found:
            raise RecordingError(
                f"{source}: no {key} for the {kind} (not on /tf_static from the IMU frame, nor "
                f"in sensor.yaml); set sensors.{key} (or sensors.kalibr for the camera)"
            )
    return found
