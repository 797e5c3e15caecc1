"""The ingest stage: raw recordings (ROS bags, EuRoC, TUM, 7-Scenes, Cambridge, CSV
folders) -> a dataset directory (docs/architecture.md, "Dataset directory").

``uwpose ingest SOURCE --out DIR [--format F] [--config FILE] [--set KEY=VALUE ...]``.
The configuration is documented in conf/ingest/default.yaml. Format readers live in
``uwpose.ingest.formats`` and are imported only when used.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uwpose.ingest.formats import READERS

if TYPE_CHECKING:
    from uwpose.ingest.summary import IngestSummary

logger = logging.getLogger(__name__)

__all__ = ["READERS", "ingest", "register"]


def ingest(
    source: str | Path,
    out: str | Path,
    fmt: str | None = None,
    config: str | Path | Mapping[str, Any] | None = None,
    overrides: Sequence[str] = (),
) -> IngestSummary:
    """Ingest a raw recording into a dataset directory; returns what was done."""
    from uwpose.ingest.pipeline import ingest as run

    return run(source, out, fmt, config, overrides)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "ingest",
        help="raw recording (ROS bags, EuRoC, TUM, 7-Scenes, Cambridge, CSV) -> dataset",
        description="Convert a raw recording into a uwpose dataset directory: images copied "
        "as they are, poses matched to image header stamps and converted to T_wc (w-first, "
        "w >= 0), stereo pairs, splits by pass / time, calibration. Settings: "
        "conf/ingest/default.yaml, overridden by SOURCE/ingest.yaml or --config, then by "
        "--set KEY=VALUE (e.g. --set sync.tolerance=0.05).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "source", type=Path, help="recording: bag, folder of bags, mav0 folder, ..."
    )
    parser.add_argument("--out", type=Path, required=True, help="dataset directory to write")
    parser.add_argument("--format", dest="fmt", choices=sorted(READERS), help="default: detect")
    parser.add_argument("--config", type=Path, help="ingest YAML (default: SOURCE/ingest.yaml)")
    parser.add_argument(
        "--set",
        dest="overrides",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY=VALUE",
        help="config overrides, e.g. --set sync.tolerance=0.05 splits.method=fraction",
    )
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    summary = ingest(args.source, args.out, args.fmt, args.config, args.overrides)
    logger.info(summary.format_text())
    for warning in summary.warnings:
        logger.warning(warning)
    return 0
