"""The dataset contract between stages: a directory with images, a manifest and metadata.

Layout (docs/architecture.md, "Dataset directory")::

    <dataset>/
      manifest.csv    one row per image (columns in MANIFEST_COLUMNS)
      metadata.json   intrinsics, stereo extrinsic, frames, units, provenance
      images/...      image files, referenced by relative paths in the manifest
      sensors/<sequence>/{imu,depth,dvl}.csv   optional vehicle sensor tables
                      (SENSOR_COLUMNS; listed in metadata.json "sensors")
      views.csv       optional: rows derived from other rows (VIEW_COLUMNS), e.g. the
                      novel views of ``synthesize``: pose = source pose * T_offset

``load_dataset`` validates everything a later stage relies on and names the file,
the row and the field of the first problem it finds. A dataset without sensors (most
public datasets) has no "sensors" entry and no sensors/ folder.
"""

from __future__ import annotations

import csv
import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.atomic import atomic_file, read_json, write_json
from uwpose.errors import DatasetError  # re-exported: uwpose.dataset.DatasetError
from uwpose.geometry import rotation_from_quat

FORMAT_NAME = "uwpose-dataset"
FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.csv"
METADATA_NAME = "metadata.json"
MANIFEST_COLUMNS = (
    "id",
    "timestamp",
    "camera",
    "image",
    "px",
    "py",
    "pz",
    "qw",
    "qx",
    "qy",
    "qz",
    "split",
    "sequence",
    "stereo_image",
)
# ``test`` lies inside the training envelope (a re-inspection), ``unexplored`` outside it;
# both are held out like ``test``: read by evaluation only.
SPLITS = ("train", "val", "test", "unexplored")
CAMERAS = ("left", "right")
POSE_CONVENTION = (
    "T_wc camera-to-world: position = camera centre in the world frame (m); "
    "quaternion Hamilton (w, x, y, z), unit norm, w >= 0, rotating camera-frame "
    "vectors into the world frame"
)
CAMERA_FRAME = "optical: x right, y down, z forward"
# Derived views (optional views.csv): the row ``id`` was made from the row ``source_id``
# as seen from T_offset, the new camera's pose in the source camera's frame, so that
# T_wc(id) = T_wc(source_id) * T_offset. Further columns are the producer's own.
VIEWS_NAME = "views.csv"
VIEW_COLUMNS = ("id", "source_id", "tx", "ty", "tz", "qw", "qx", "qy", "qz")
VIEW_POSE_TOLERANCE_M = 1e-9  # manifest floats are written with repr: compositions round-trip
UNITS = {"position": "m", "timestamp": "s", "angle": "deg"}
SENSORS_DIR = "sensors"
# Vehicle sensor tables: column -> unit. imu: gyro w_B and specific force
# f_B = R_WB^T (a_W - g_W) in the body (IMU) frame; depth: world height z_W of the
# pressure sensor; dvl: velocity over ground of the DVL, in the DVL's frame.
SENSOR_COLUMNS: dict[str, dict[str, str]] = {
    "imu": {
        "timestamp": "s",
        "wx": "rad/s",
        "wy": "rad/s",
        "wz": "rad/s",
        "ax": "m/s^2",
        "ay": "m/s^2",
        "az": "m/s^2",
    },
    "depth": {"timestamp": "s", "z": "m"},
    "dvl": {"timestamp": "s", "vx": "m/s", "vy": "m/s", "vz": "m/s"},
}
SENSOR_MEANING = {
    "imu": "angular rate w_B and specific force f_B = R_WB^T (a_W - g_W) of the body (IMU) "
    "frame, in the body frame; g_W = (0, 0, -g)",
    "depth": "world height z_W of the pressure sensor, converted from pressure (pressure)",
    "dvl": "velocity over ground of the DVL origin, in the DVL frame (extrinsics.T_body_dvl)",
}


@dataclass
class Manifest:
    """Column arrays of a manifest; row i describes one image."""

    ids: np.ndarray
    timestamps: np.ndarray
    cameras: np.ndarray
    images: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    splits: np.ndarray
    sequences: np.ndarray
    stereo_images: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = len(self.ids)
        if self.stereo_images is None:
            self.stereo_images = np.full(n, "", dtype=object)
        for name in ("ids", "cameras", "images", "splits", "sequences", "stereo_images"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=object))
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64)
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(n, 3)
        self.quaternions = np.asarray(self.quaternions, dtype=np.float64).reshape(n, 4)

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, mask: np.ndarray) -> Manifest:
        return Manifest(
            ids=self.ids[mask],
            timestamps=self.timestamps[mask],
            cameras=self.cameras[mask],
            images=self.images[mask],
            positions=self.positions[mask],
            quaternions=self.quaternions[mask],
            splits=self.splits[mask],
            sequences=self.sequences[mask],
            stereo_images=self.stereo_images[mask],
        )

    def split(self, name: str) -> Manifest:
        return self.select(self.splits == name)

    @staticmethod
    def concatenate(parts: list[Manifest]) -> Manifest:
        def cat(attr: str) -> np.ndarray:
            return np.concatenate([getattr(p, attr) for p in parts])

        return Manifest(
            ids=cat("ids"),
            timestamps=cat("timestamps"),
            cameras=cat("cameras"),
            images=cat("images"),
            positions=cat("positions"),
            quaternions=cat("quaternions"),
            splits=cat("splits"),
            sequences=cat("sequences"),
            stereo_images=cat("stereo_images"),
        )

    def rows(self) -> list[dict[str, str]]:
        out = []
        for i in range(len(self)):
            p, q = self.positions[i], self.quaternions[i]
            out.append(
                {
                    "id": self.ids[i],
                    "timestamp": f"{self.timestamps[i]:.9f}",
                    "camera": self.cameras[i],
                    "image": self.images[i],
                    "px": repr(float(p[0])),
                    "py": repr(float(p[1])),
                    "pz": repr(float(p[2])),
                    "qw": repr(float(q[0])),
                    "qx": repr(float(q[1])),
                    "qy": repr(float(q[2])),
                    "qz": repr(float(q[3])),
                    "split": self.splits[i],
                    "sequence": self.sequences[i],
                    "stereo_image": self.stereo_images[i] or "",
                }
            )
        return out


@dataclass
class SensorTable:
    """One sensor's readings in one sequence: stamps (int ns) and values (N, columns - 1)
    in the order and units of ``SENSOR_COLUMNS[kind]``."""

    kind: str
    stamps_ns: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        self.stamps_ns = np.asarray(self.stamps_ns, dtype=np.int64).reshape(-1)
        width = len(SENSOR_COLUMNS[self.kind]) - 1
        self.values = np.asarray(self.values, dtype=np.float64).reshape(len(self.stamps_ns), width)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(SENSOR_COLUMNS[self.kind])

    @property
    def timestamps(self) -> np.ndarray:
        """Float seconds, as in the manifest (``stamps_ns`` keeps the exact nanoseconds)."""
        return self.stamps_ns * 1e-9

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.columns.index(name) - 1]


def validate_sensor_table(table: SensorTable, source: str | Path) -> None:
    """Stamps positive and increasing, values finite; DatasetError naming line and field."""
    columns, stamps = table.columns, table.stamps_ns
    missing = np.flatnonzero(stamps <= 0)
    if missing.size:
        raise DatasetError(
            f"{source}: line {int(missing[0]) + 2}, field 'timestamp': missing or not positive"
        )
    back = np.flatnonzero(np.diff(stamps) <= 0)
    if back.size:
        i = int(back[0]) + 1
        now, before = _seconds(int(stamps[i])), _seconds(int(stamps[i - 1]))
        raise DatasetError(
            f"{source}: line {i + 2}, field 'timestamp': {now} s does not come after the "
            f"previous row's {before} s (stamps must increase)"
        )
    bad = ~np.isfinite(table.values)
    if np.any(bad):
        row, col = (int(v[0]) for v in np.nonzero(bad))
        raise DatasetError(
            f"{source}: line {row + 2}, field '{columns[col + 1]}': expected a finite number "
            f"({SENSOR_COLUMNS[table.kind][columns[col + 1]]}), got {table.values[row, col]}"
        )


def _seconds(stamp_ns: int) -> str:
    return f"{stamp_ns // 1_000_000_000}.{stamp_ns % 1_000_000_000:09d}"


def write_sensor_table(path: str | os.PathLike, table: SensorTable) -> None:
    """CSV with a header of the columns; stamps as exact decimal seconds."""
    lines = [",".join(table.columns)]
    for stamp, row in zip(table.stamps_ns.tolist(), table.values.tolist(), strict=True):
        lines.append(",".join([_seconds(stamp), *(repr(float(v)) for v in row)]))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as handle:
        handle.write("\n".join(lines) + "\n")


def _stamp_ns(text: str) -> int:
    """Decimal seconds to integer nanoseconds, exactly; -1 when it is not a time."""
    whole, _, frac = text.strip().partition(".")
    if not whole.isdigit() or (frac and not frac.isdigit()) or len(frac) > 9:
        return -1
    return int(whole) * 1_000_000_000 + int((frac + "000000000")[:9])


def read_sensor_table(path: str | os.PathLike, kind: str) -> SensorTable:
    """Read and validate one table (header, columns, stamps, finite values)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise DatasetError(f"{path}: sensor table not found") from None
    expected = list(SENSOR_COLUMNS[kind])
    header = lines[0].split(",") if lines else []
    if header != expected:
        raise DatasetError(f"{path}: line 1: expected the columns {expected}, got {header}")
    stamps, rows = [], []
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        if len(fields) != len(expected):
            raise DatasetError(
                f"{path}: line {number}: expected {len(expected)} fields, got {len(fields)}"
            )
        stamp = _stamp_ns(fields[0])
        if stamp < 0:
            raise DatasetError(
                f"{path}: line {number}, field 'timestamp': expected seconds, got {fields[0]!r}"
            )
        stamps.append(stamp)
        rows.append(
            [
                _float(v, f"{path}: line {number}", c)
                for v, c in zip(fields[1:], expected[1:], strict=True)
            ]
        )
    if not rows:
        raise DatasetError(f"{path}: no rows")
    table = SensorTable(kind, np.array(stamps, dtype=np.int64), np.array(rows))
    validate_sensor_table(table, path)
    return table


def _sensor_entries(metadata: dict[str, Any], meta_path: Path) -> dict[str, dict[str, str]]:
    """metadata['sensors']['tables'] checked: sequence -> kind -> relative path."""
    sensors = metadata.get("sensors")
    if sensors is None:
        return {}
    tables = sensors.get("tables") if isinstance(sensors, dict) else None
    if not isinstance(tables, dict):
        raise DatasetError(
            f"{meta_path}, field 'sensors.tables': expected a mapping sequence -> kind -> path"
        )
    units = sensors.get("units", {})
    for sequence, entry in tables.items():
        for kind, rel in (entry or {}).items():
            where = f"{meta_path}, field 'sensors.tables.{sequence}.{kind}'"
            if kind not in SENSOR_COLUMNS:
                raise DatasetError(
                    f"{where}: unknown sensor, expected one of {list(SENSOR_COLUMNS)}"
                )
            if not isinstance(rel, str) or not _inside(rel):
                raise DatasetError(f"{where}: path {rel!r} escapes the dataset directory")
            if units.get(kind) != SENSOR_COLUMNS[kind]:
                raise DatasetError(
                    f"{meta_path}, field 'sensors.units.{kind}': expected {SENSOR_COLUMNS[kind]}, "
                    f"got {units.get(kind)!r}"
                )
    return tables


@dataclass
class DerivedViews:
    """Rows of views.csv: ``ids[i]`` seen from ``offsets`` (T_offset) of ``source_ids[i]``."""

    ids: np.ndarray
    source_ids: np.ndarray
    positions: np.ndarray  # (N, 3) T_offset translation, source camera frame (m)
    quaternions: np.ndarray  # (N, 4) T_offset rotation, w-first, w >= 0
    extra: dict[str, list[str]] = field(default_factory=dict)  # producer's columns, as text

    def __len__(self) -> int:
        return len(self.ids)


@dataclass
class Dataset:
    root: Path
    manifest: Manifest
    metadata: dict[str, Any]
    views: DerivedViews | None = None

    @property
    def name(self) -> str:
        return str(self.metadata.get("name", self.root.name))

    def image_path(self, relative: str) -> Path:
        return self.root / relative

    def split(self, name: str) -> Manifest:
        return self.manifest.split(name)

    def sensor_sequences(self) -> list[str]:
        """Sequences with sensor tables (none for a dataset without sensors)."""
        return sorted((self.metadata.get("sensors") or {}).get("tables", {}))

    def sensors(self, sequence: str) -> dict[str, SensorTable]:
        """The sensor tables of ``sequence`` by kind (imu, depth, dvl); {} when it has none.
        Units, frames and extrinsics: ``metadata['sensors']``."""
        entry = (self.metadata.get("sensors") or {}).get("tables", {}).get(sequence, {})
        return {kind: read_sensor_table(self.root / rel, kind) for kind, rel in entry.items()}


def write_manifest(path: str | os.PathLike, manifest: Manifest) -> None:
    with atomic_file(path) as handle:
        writer = csv.DictWriter(handle, fieldnames=MANIFEST_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(manifest.rows())


def base_metadata(name: str, **extra: Any) -> dict[str, Any]:
    """Metadata fields every dataset carries; callers add cameras, T_lr, provenance."""
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "name": name,
        "pose_convention": POSE_CONVENTION,
        "camera_frame": CAMERA_FRAME,
        "units": dict(UNITS),
        **extra,
    }


def write_dataset(
    root: str | os.PathLike,
    manifest: Manifest,
    metadata: dict[str, Any],
    sensors: dict[str, dict[str, SensorTable]] | None = None,
) -> None:
    """Write manifest and metadata into ``root`` (images must already be there).

    ``sensors``: sequence -> kind -> table, written to ``sensors/<sequence>/<kind>.csv``;
    ``metadata['sensors']`` (frames, extrinsics, ...) gains their paths and units."""
    root = Path(root)
    validate_manifest(manifest, root, root / MANIFEST_NAME)
    if sensors:
        metadata = dict(metadata)
        section = dict(metadata.get("sensors") or {})
        tables: dict[str, dict[str, str]] = {}
        for sequence, by_kind in sensors.items():
            for kind, table in by_kind.items():
                rel = f"{SENSORS_DIR}/{sequence}/{kind}.csv"
                validate_sensor_table(table, rel)
                write_sensor_table(root / rel, table)
                tables.setdefault(sequence, {})[kind] = rel
        kinds = sorted({k for by_kind in sensors.values() for k in by_kind})
        section["tables"] = tables
        section["units"] = {kind: dict(SENSOR_COLUMNS[kind]) for kind in kinds}
        section["meaning"] = {kind: SENSOR_MEANING[kind] for kind in kinds}
        metadata["sensors"] = section
    write_manifest(root / MANIFEST_NAME, manifest)
    write_json(root / METADATA_NAME, metadata)


def _float(value: str, where: str, column: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise DatasetError(f"{where}, field '{column}': expected a number, got {value!r}") from None


def read_manifest(path: str | os.PathLike) -> Manifest:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: manifest not found")
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        header = reader.fieldnames or []
        required = [c for c in MANIFEST_COLUMNS if c != "stereo_image"]
        missing = [c for c in required if c not in header]
        if missing:
            raise DatasetError(
                f"{path}: missing column(s) {missing}; expected columns {list(MANIFEST_COLUMNS)}"
            )
        cols: dict[str, list] = {c: [] for c in MANIFEST_COLUMNS}
        for line, row in enumerate(reader, start=2):
            where = f"{path}: line {line} (id {row.get('id')!r})"
            for c in ("id", "camera", "image", "split", "sequence"):
                cols[c].append(row[c] or "")
            cols["stereo_image"].append(row.get("stereo_image") or "")
            for c in ("timestamp", "px", "py", "pz", "qw", "qx", "qy", "qz"):
                cols[c].append(_float(row[c], where, c))
    return Manifest(
        ids=np.array(cols["id"], dtype=object),
        timestamps=np.array(cols["timestamp"]),
        cameras=np.array(cols["camera"], dtype=object),
        images=np.array(cols["image"], dtype=object),
        positions=np.stack([cols["px"], cols["py"], cols["pz"]], axis=-1)
        if cols["id"]
        else np.zeros((0, 3)),
        quaternions=np.stack([cols["qw"], cols["qx"], cols["qy"], cols["qz"]], axis=-1)
        if cols["id"]
        else np.zeros((0, 4)),
        splits=np.array(cols["split"], dtype=object),
        sequences=np.array(cols["sequence"], dtype=object),
        stereo_images=np.array(cols["stereo_image"], dtype=object),
    )


def _inside(relative: str) -> bool:
    """A relative path that stays inside the dataset directory (checked lexically: cheap
    enough for every row of a large manifest)."""
    if not relative or os.path.isabs(relative):
        return False
    normal = os.path.normpath(relative)
    return normal != ".." and not normal.startswith(".." + os.sep)


def validate_manifest(manifest: Manifest, root: Path, source: Path) -> None:
    """Check every row against the contract; raise DatasetError naming row and field."""
    seen: set[str] = set()
    for i in range(len(manifest)):
        where = f"{source}: line {i + 2} (id {manifest.ids[i]!r})"
        ident = manifest.ids[i]
        if not ident:
            raise DatasetError(f"{where}, field 'id': expected a non-empty id")
        if ident in seen:
            raise DatasetError(f"{where}, field 'id': duplicate id")
        seen.add(ident)
        if not np.isfinite(manifest.timestamps[i]):
            raise DatasetError(f"{where}, field 'timestamp': expected a finite number")
        if manifest.cameras[i] not in CAMERAS:
            raise DatasetError(
                f"{where}, field 'camera': expected one of {CAMERAS}, got {manifest.cameras[i]!r}"
            )
        if manifest.splits[i] not in SPLITS:
            raise DatasetError(
                f"{where}, field 'split': expected one of {SPLITS}, got {manifest.splits[i]!r}"
            )
        for axis, column in enumerate(("px", "py", "pz")):
            if not np.isfinite(manifest.positions[i, axis]):
                raise DatasetError(f"{where}, field '{column}': expected a finite position (m)")
        q = manifest.quaternions[i]
        norm = float(np.linalg.norm(q))
        if not np.all(np.isfinite(q)) or norm < 1e-12:
            raise DatasetError(
                f"{where}, fields 'qw,qx,qy,qz': expected a finite non-zero quaternion, got {q}"
            )
        if abs(norm - 1.0) > 1e-6:
            raise DatasetError(
                f"{where}, fields 'qw,qx,qy,qz': expected a unit quaternion, norm is {norm:.6g}"
            )
        for column, rel in (
            ("image", manifest.images[i]),
            ("stereo_image", manifest.stereo_images[i]),
        ):
            if column == "stereo_image" and not rel:
                continue
            if not _inside(rel):
                raise DatasetError(
                    f"{where}, field '{column}': path {rel!r} escapes the dataset directory {root}"
                )
            if not (root / rel).is_file():
                raise DatasetError(f"{where}, field '{column}': image file {root / rel} not found")


def write_views(path: str | os.PathLike, views: DerivedViews) -> None:
    columns = [*VIEW_COLUMNS, *views.extra]
    with atomic_file(path) as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for i in range(len(views)):
            p, q = views.positions[i], views.quaternions[i]
            extra = [views.extra[c][i] for c in views.extra]
            writer.writerow(
                [
                    views.ids[i],
                    views.source_ids[i],
                    *map(repr, map(float, p)),
                    *map(repr, map(float, q)),
                    *extra,
                ]
            )


def read_views(path: str | os.PathLike) -> DerivedViews:
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        header = list(reader.fieldnames or [])
        missing = [c for c in VIEW_COLUMNS if c not in header]
        if missing:
            raise DatasetError(
                f"{path}: missing column(s) {missing}; expected {list(VIEW_COLUMNS)}"
            )
        rows = list(reader)
    numbers = np.zeros((len(rows), 7))
    for line, row in enumerate(rows, start=2):
        where = f"{path}: line {line} (id {row.get('id')!r})"
        numbers[line - 2] = [_float(row[c], where, c) for c in VIEW_COLUMNS[2:]]
    extra = {c: [row[c] or "" for row in rows] for c in header if c not in VIEW_COLUMNS}
    return DerivedViews(
        ids=np.array([row["id"] for row in rows], dtype=object),
        source_ids=np.array([row["source_id"] for row in rows], dtype=object),
        positions=numbers[:, :3],
        quaternions=numbers[:, 3:],
        extra=extra,
    )


def validate_views(views: DerivedViews, manifest: Manifest, source: Path) -> None:
    """Every derived row and its source are manifest rows, and its pose is the source's
    pose composed with its offset (T_wc = T_wc_source * T_offset)."""
    index = {ident: i for i, ident in enumerate(manifest.ids)}
    for i in range(len(views)):
        where = f"{source}: line {i + 2} (id {views.ids[i]!r})"
        for column, ident in (("id", views.ids[i]), ("source_id", views.source_ids[i])):
            if ident not in index:
                raise DatasetError(f"{where}, field '{column}': {ident!r} is no manifest row")
        norm = float(np.linalg.norm(views.quaternions[i]))
        if not np.all(np.isfinite(views.positions[i])) or abs(norm - 1.0) > 1e-6:
            raise DatasetError(f"{where}, fields 'tx..qz': expected a finite unit-quaternion pose")
    if not len(views):
        return
    rows = np.array([index[i] for i in views.ids])
    src = np.array([index[i] for i in views.source_ids])
    rot = rotation_from_quat(manifest.quaternions[src])
    positions = manifest.positions[src] + rot.apply(views.positions)
    composed = (rot * rotation_from_quat(views.quaternions)).as_quat(scalar_first=True)
    dot = np.abs(np.sum(composed * manifest.quaternions[rows], axis=1))
    gap = np.linalg.norm(positions - manifest.positions[rows], axis=1)
    bad = np.flatnonzero((gap > VIEW_POSE_TOLERANCE_M) | (dot < 1.0 - 1e-12))
    if bad.size:
        i = int(bad[0])
        raise DatasetError(
            f"{source}: line {i + 2} (id {views.ids[i]!r}): the manifest pose is not the pose of "
            f"{views.source_ids[i]!r} composed with the offset (T_wc = T_wc_source * T_offset)"
        )


def load_dataset(root: str | os.PathLike) -> Dataset:
    """Read and validate a dataset directory."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset directory not found")
    meta_path = root / METADATA_NAME
    try:
        metadata = read_json(meta_path)
    except (FileNotFoundError, ValueError) as exc:
        raise DatasetError(str(exc)) from None
    if metadata.get("format") != FORMAT_NAME:
        raise DatasetError(
            f"{meta_path}, field 'format': expected {FORMAT_NAME!r}, got {metadata.get('format')!r}"
        )
    if metadata.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{meta_path}, field 'format_version': expected {FORMAT_VERSION}, "
            f"got {metadata.get('format_version')!r}"
        )
    manifest_path = root / MANIFEST_NAME
    manifest = read_manifest(manifest_path)
    validate_manifest(manifest, root, manifest_path)
    for entry in _sensor_entries(metadata, meta_path).values():
        for kind, rel in entry.items():
            read_sensor_table(root / rel, kind)
    views = None
    if (root / VIEWS_NAME).is_file():
        views = read_views(root / VIEWS_NAME)
        validate_views(views, manifest, root / VIEWS_NAME)
    return Dataset(root=root, manifest=manifest, metadata=metadata, views=views)


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def dataset_fingerprint(root: str | os.PathLike) -> str:
    """Short content hash of manifest, metadata and the sensor tables (images are hashed
    by DVC). A dataset without sensors hashes as before they existed."""
    root = Path(root)
    digest = hashlib.sha256()
    for name in (MANIFEST_NAME, METADATA_NAME):
        digest.update(file_sha256(root / name).encode())
    tables = (read_json(root / METADATA_NAME).get("sensors") or {}).get("tables", {})
    for rel in sorted(rel for entry in tables.values() for rel in entry.values()):
        digest.update(f"{rel}:{file_sha256(root / rel)}".encode())
    return digest.hexdigest()[:16]
