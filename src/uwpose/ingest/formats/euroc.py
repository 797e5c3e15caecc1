"""EuRoC / ASL folders: ``<pass>/mav0/{cam0,cam1,state_groundtruth_estimate0}``.

One pass = one sequence, named after the folder holding ``mav0``. Images are
``cam*/data/<file>`` listed in ``cam*/data.csv`` (``#timestamp [ns],filename``);
``cam*/sensor.yaml`` gives ``T_BS`` (sensor to body, 4x4 row-major), ``intrinsics
[fu, fv, cu, cv]``, ``distortion_coefficients`` and ``resolution``. The ground truth
``data.csv`` rows are ``timestamp, p_RS_R xyz, q_RS wxyz, ...``: the body pose, so the
camera pose is T_W_cam0 = T_W_body * T_BS(cam0), and T_lr = T_BS(cam0)^-1 T_BS(cam1).

Vehicle sensors, when ``euroc.imu`` / ``depth`` / ``dvl`` name their folders: EuRoC's
``imu0/data.csv`` (``#timestamp [ns], w_RS_S xyz [rad s^-1], a_RS_S xyz [m s^-2]``) and
the same layout for ``depth0`` (``p [Pa]``) and ``dvl0`` (``v_x, v_y, v_z [m s^-1]``, DVL
frame). Each folder's sensor.yaml T_BS places it in the folder's body frame, so the
extrinsics in the IMU's frame are T_BS(imu)^-1 T_BS(sensor).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from omegaconf import DictConfig

from uwpose.errors import RecordingError
from uwpose.geometry import Pose
from uwpose.ingest.calib import camera_entry, pose_from_config, same_calibration
from uwpose.ingest.config import plain
from uwpose.ingest.formats.common import floats, read_table, select_sequences
from uwpose.ingest.model import (
    Calibration,
    Frames,
    PoseTrack,
    RawSequence,
    Recording,
    SensorStream,
    check_increasing,
)
from uwpose.ingest.sink import ImageSink

NAME = "euroc"
DESCRIPTION = "EuRoC / ASL folders (mav0 per pass)"
DISTORTION_MODELS = {"radial-tangential": "plumb_bob", "radtan": "plumb_bob"}
SENSOR_COLUMNS = {"imu": 6, "depth": 1, "dvl": 3}  # value columns after the stamp


def find_passes(source: Path) -> list[tuple[str, Path]]:
    if source.name == "mav0" and source.is_dir():
        return [(source.parent.name, source)]
    if (source / "mav0").is_dir():
        return [(source.name, source / "mav0")]
    if not source.is_dir():
        return []
    return sorted((d.name, d / "mav0") for d in source.iterdir() if (d / "mav0").is_dir())


def detect(source: Path, cfg: DictConfig) -> bool:
    return bool(find_passes(source))


def read_sensor(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingError(f"{path}: sensor.yaml not found") from None
    # Some ASL files start with an OpenCV '%YAML:1.0' directive that PyYAML rejects.
    text = "\n".join(line for line in text.splitlines() if not line.startswith("%YAML"))
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise RecordingError(f"{path}: expected a YAML mapping")
    return data


def sensor_pose(sensor: dict[str, Any], path: Path) -> Pose:
    try:
        t_bs = sensor["T_BS"]
        data = t_bs["data"] if isinstance(t_bs, dict) else t_bs
        return Pose.from_matrix(np.asarray(data, dtype=np.float64).reshape(4, 4))
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(
            f"{path}, field 'T_BS': expected 16 row-major values ({exc})"
        ) from None


def sensor_camera(sensor: dict[str, Any], path: Path) -> dict[str, Any]:
    try:
        fu, fv, cu, cv = (float(v) for v in sensor["intrinsics"])
        width, height = (int(v) for v in sensor["resolution"])
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(
            f"{path}, fields 'intrinsics' / 'resolution': expected [fu, fv, cu, cv] and "
            f"[w, h] ({exc})"
        ) from None
    model = str(sensor.get("distortion_model", "radial-tangential"))
    return camera_entry(
        width,
        height,
        [[fu, 0.0, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]],
        sensor.get("distortion_coefficients", []),
        DISTORTION_MODELS.get(model, model),
    )


def read_camera(
    mav0: Path, cam: str, side: str, sequence: str, sink: ImageSink
) -> tuple[Frames, dict[str, Any]]:
    folder = mav0 / cam
    table = folder / "data.csv"
    stamps, paths = [], []
    stem = f"{sequence}_" if side == "left" else f"{sequence}_r"
    for index, (line, fields) in enumerate(read_table(table, 2, ",")):
        try:
            stamps.append(int(fields[0]))
        except ValueError:
            raise RecordingError(
                f"{table}: line {line}: expected a timestamp in ns, got {fields[0]!r}"
            ) from None
        paths.append(
            sink.copy_file(side, sequence, f"{stem}{index:06d}", folder / "data" / fields[1])
        )
    if not paths:
        raise RecordingError(f"{table}: no images listed")
    frames = Frames(np.asarray(stamps, dtype=np.int64), paths)
    check_increasing(frames.stamps_ns, str(table))
    return frames, read_sensor(folder / "sensor.yaml")


def read_groundtruth(path: Path) -> PoseTrack:
    stamps, rows = [], []
    for line, fields in read_table(path, 8, ","):
        try:
            stamps.append(int(fields[0]))
        except ValueError:
            raise RecordingError(
                f"{path}: line {line}: expected a timestamp in ns, got {fields[0]!r}"
            ) from None
        rows.append(floats(fields, slice(1, 8), path, line))
    if not rows:
        raise RecordingError(f"{path}: no ground-truth poses")
    data = np.asarray(rows, dtype=np.float64)
    return PoseTrack.build(stamps, data[:, :3], data[:, 3:7], str(path))


def read_sensor_folder(mav0: Path, folder: str, kind: str) -> tuple[SensorStream, Pose]:
    """One sensor folder: its data.csv as a stream and its T_BS."""
    table = mav0 / folder / "data.csv"
    if not table.is_file():
        raise RecordingError(
            f"{table}: not found (config euroc.{kind} names the folder {folder!r}); "
            f"folders present: {sorted(p.name for p in mav0.iterdir() if p.is_dir())}"
        )
    width = SENSOR_COLUMNS[kind]
    header = table.read_text(encoding="utf-8").splitlines()[:1]
    names = [c.strip().lstrip("#") for c in header[0].split(",")] if header else []
    fields = tuple(names[1 : 1 + width]) if len(names) > width else ()
    stamps, rows, lines = [], [], []
    for line, cols in read_table(table, 1 + width, ","):
        try:
            stamps.append(int(cols[0]) if cols[0] else 0)
        except ValueError:
            raise RecordingError(
                f"{table}: line {line}, field {names[0] if names else 'timestamp'!r}: expected a "
                f"timestamp in ns, got {cols[0]!r}"
            ) from None
        rows.append(floats(cols, slice(1, 1 + width), table, line))
        lines.append(line)
    stream = SensorStream(
        kind,
        np.asarray(stamps, dtype=np.int64),
        np.asarray(rows, dtype=np.float64).reshape(-1, width),
        str(table),
        folder,
        fields,
        np.asarray(lines),
    )
    stream.check()
    return stream, sensor_pose(
        read_sensor(mav0 / folder / "sensor.yaml"), mav0 / folder / "sensor.yaml"
    )


def read_sensors(
    mav0: Path, cfg: DictConfig, t_bs_left: Pose
) -> tuple[dict[str, SensorStream], dict[str, Pose]]:
    """The configured sensor folders and their extrinsics in the IMU's frame."""
    streams, poses = {}, {}
    for kind in ("imu", "depth", "dvl"):
        if folder := cfg.euroc[kind]:
            streams[kind], poses[kind] = read_sensor_folder(mav0, folder, kind)
    extrinsics = {}
    if "imu" in poses:
        imu_inv = poses["imu"].inverse()
        extrinsics["T_body_camera"] = imu_inv * t_bs_left
        for kind, key in (("depth", "T_body_depth"), ("dvl", "T_body_dvl")):
            if kind in poses:
                extrinsics[key] = imu_inv * poses[kind]
    return streams, extrinsics


def read_pass(
    name: str, mav0: Path, cfg: DictConfig, sink: ImageSink
) -> tuple[RawSequence, Calibration]:
    opts = cfg.euroc
    left, left_sensor = read_camera(mav0, opts.left, "left", name, sink)
    cameras = {"left": sensor_camera(left_sensor, mav0 / opts.left / "sensor.yaml")}
    t_bs_left = sensor_pose(left_sensor, mav0 / opts.left / "sensor.yaml")
    right, t_lr = None, None
    if opts.right:
        right, right_sensor = read_camera(mav0, opts.right, "right", name, sink)
        path = mav0 / opts.right / "sensor.yaml"
        cameras["right"] = sensor_camera(right_sensor, path)
        t_lr = t_bs_left.inverse() * sensor_pose(right_sensor, path)
    gt = mav0 / opts.pose / "data.csv"
    body_camera = pose_from_config(plain(cfg.pose.T_body_camera), "pose.T_body_camera")
    sequence = RawSequence(
        name=name,
        source=str(mav0.parent),
        left=left,
        right=right,
        poses=read_groundtruth(gt),
        pose_source=str(gt),
        body_camera=body_camera or t_bs_left,
    )
    sequence.sensors, sequence.sensor_extrinsics = read_sensors(mav0, cfg, t_bs_left)
    return sequence, Calibration(cameras, t_lr, f"{mav0 / opts.left / 'sensor.yaml'} (T_BS)")


def read(source: Path, cfg: DictConfig, sink: ImageSink) -> Recording:
    passes = select_sequences(find_passes(source), cfg.sequences, source)
    sequences, calibration = [], None
    for name, mav0 in passes:
        sequence, calib = read_pass(name, mav0, cfg, sink)
        sequences.append(sequence)
        if calibration is None:
            calibration = calib
        elif not same_calibration(calibration, calib):
            raise RecordingError(
                f"{mav0}: sensor.yaml calibration differs from that of {passes[0][1]}"
            )
    return Recording(
        sequences=sequences,
        calibration=calibration or Calibration(),
        world_frame="",
        provenance={"passes": [str(p) for _, p in passes]},
    )
