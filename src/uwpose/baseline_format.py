"""The baselines directory (a contract module): what ``uwpose baselines`` writes once per
dataset and ``uwpose evaluate`` reads for every model, so that a retrieval whose
vocabulary costs seconds to learn is fitted once per dataset, not once per evaluation.

Layout of ``data/baselines/<dataset>/``:

- ``baselines.json``: ``format``, ``format_version``, ``dataset``, ``source_fingerprint``
  (the normalised data's, checked by the reader), ``settings`` (conf/baselines/default.yaml as
  used), ``splits`` (split -> method -> its JSON fields, e.g. the cost per query);
- ``<split>.csv``: one row per query frame and method: ``id, method, train_row,
  train_id, px, py, pz, qw, qx, qy, qz`` (metres, w-first unit quaternion, T_wc;
  ``train_row`` / ``train_id`` empty for the mean pose).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.atomic import read_json, write_json
from uwpose.baselines import METHODS, BaselineAnswer
from uwpose.errors import DatasetError

FORMAT_NAME = "uwpose-baselines"
FORMAT_VERSION = 1
INDEX_NAME = "baselines.json"
COLUMNS = ("id", "method", "train_row", "train_id", "px", "py", "pz", "qw", "qx", "qy", "qz")


def write_baselines(
    out: Path,
    dataset: str,
    fingerprint: str,
    settings: Mapping[str, Any],
    answers: Mapping[str, Mapping[str, BaselineAnswer]],
    query_ids: Mapping[str, Sequence[str]],
    train_ids: Sequence[str],
) -> None:
    """Write ``answers`` (split -> method -> answer) into the folder ``out`` (which the
    caller makes atomic)."""
    for split, by_method in answers.items():
        with open(out / f"{split}.csv", "w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(COLUMNS)
            for method, answer in by_method.items():
                rows = answer.train_rows
                for i, frame_id in enumerate(query_ids[split]):
                    row = "" if rows is None else int(rows[i])
                    name = "" if rows is None else train_ids[int(rows[i])]
                    pose = [repr(float(v)) for v in answer.poses[i]]
                    writer.writerow([frame_id, method, row, name, *pose])
    index = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "dataset": dataset,
        "source_fingerprint": fingerprint,
        "settings": dict(settings),
        "splits": {s: {m: a.info for m, a in by.items()} for s, by in answers.items()},
    }
    write_json(out / INDEX_NAME, index)


def read_baselines(
    folder: Path, split: str, frame_ids: Sequence[str], fingerprint: str
) -> dict[str, BaselineAnswer]:
    """method -> answer for ``split``, checked against the normalised data evaluated:
    the same source fingerprint and the same frames in the same order."""
    index = read_json(folder / INDEX_NAME)
    where = folder / INDEX_NAME
    if index.get("format") != FORMAT_NAME or index.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{where}: expected format {FORMAT_NAME!r} version {FORMAT_VERSION}, got "
            f"{index.get('format')!r} version {index.get('format_version')!r}"
        )
    if index.get("source_fingerprint") != fingerprint:
        raise DatasetError(
            f"{where}, field 'source_fingerprint': {index.get('source_fingerprint')!r}, but "
            f"the normalised data's is {fingerprint!r}: the baselines are of other data "
            "(rerun `uwpose baselines`)"
        )
    if split not in index.get("splits", {}):
        raise DatasetError(
            f"{where}, field 'splits': no {split!r} (has {sorted(index.get('splits', {}))})"
        )
    return _read_split(folder / f"{split}.csv", list(frame_ids), index["splits"][split])


def _read_split(path: Path, frame_ids: list[str], infos: Mapping[str, Any]) -> dict:
    rows: dict[str, list[list[str]]] = {}
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.reader(handle)
            if tuple(next(reader, ())) != COLUMNS:
                raise DatasetError(f"{path}: expected the header {','.join(COLUMNS)}")
            for row in reader:
                rows.setdefault(row[1], []).append(row)
    except FileNotFoundError:
        raise DatasetError(f"{path}: file not found (listed in {INDEX_NAME})") from None
    out = {}
    for method in [m for m in METHODS if m in rows] + [m for m in rows if m not in METHODS]:
        found = rows[method]
        if [r[0] for r in found] != frame_ids:
            raise DatasetError(
                f"{path}, method {method!r}: its frame ids are not the evaluated split's "
                f"({len(found)} rows against {len(frame_ids)} frames)"
            )
        poses = np.array([[float(v) for v in r[4:]] for r in found])
        train_rows = None if found[0][2] == "" else np.array([int(r[2]) for r in found])
        out[method] = BaselineAnswer(poses, train_rows, dict(infos.get(method, {})))
    return out
