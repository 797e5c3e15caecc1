"""`uwpose compare RUN_A RUN_B ...`: chosen MLflow runs side by side.

A run is named by its run id or its run name. Rows are the runs' identifying
parameters or tags (model, dataset, backbone, head, beta) and metrics: by default
the test errors `uwpose evaluate` logs and the baselines' medians; ``--metric``
adds names or shell patterns (``'test_accuracy_*'``).
"""

from __future__ import annotations

import fnmatch
from collections.abc import Sequence
from typing import Any

from uwpose.errors import ConfigError
from uwpose.tracking import tracking_uri

FIELDS = ("model", "dataset", "backbone", "head", "beta")
DEFAULT_METRICS = (
    "test_position_error_m_mean",
    "test_position_error_m_median",
    "test_orientation_error_deg_mean",
    "test_orientation_error_deg_median",
    "test_baseline_mean_pose_position_error_m_median",
    "test_baseline_nearest_neighbour_position_error_m_median",
    "test_baseline_densevlad_position_error_m_median",
    "test_inference_ms_per_image",
)


def find_run(client: Any, name_or_id: str) -> Any:
    """The run with this id, else the most recent run with this run name."""
    from mlflow.exceptions import MlflowException

    try:
        return client.get_run(name_or_id)
    except MlflowException:
        pass
    experiments = [e.experiment_id for e in client.search_experiments()]
    escaped = name_or_id.replace("'", "\\'")
    runs = client.search_runs(
        experiments,
        filter_string=f"tags.mlflow.runName = '{escaped}'",
        order_by=["attributes.start_time DESC"],
        max_results=1,
    )
    if not runs:
        raise ConfigError(f"MLflow run {name_or_id!r}: no run with that id or run name")
    return runs[0]


def _field(run: Any, key: str) -> str:
    return str(run.data.params.get(key) or run.data.tags.get(key) or "-")


def table_rows(runs: Sequence[Any], patterns: Sequence[str]) -> list[list[str]]:
    """[name, value per run] rows: fields, then metrics matching the patterns, in order."""
    rows = [["run name", *(r.info.run_name or "-" for r in runs)]]
    rows += [[key, *(_field(r, key) for r in runs)] for key in FIELDS]
    available = sorted({k for r in runs for k in r.data.metrics})
    names: list[str] = []
    for pattern in patterns:
        names += [k for k in available if fnmatch.fnmatchcase(k, pattern) and k not in names]
    for name in names:
        values = [r.data.metrics.get(name) for r in runs]
        rows.append([name, *("-" if v is None else f"{v:.4g}" for v in values)])
    return rows


def format_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table whose columns are padded, so it also reads as plain text."""
    table = [list(header), *map(list, rows)]
    widths = [max(len(row[i]) for row in table) for i in range(len(header))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |"
             for row in table]  # fmt: skip
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def compare(run_names: Sequence[str], tracking_uri: str, patterns: Sequence[str]) -> str:
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri)
    runs = [find_run(client, name) for name in run_names]
    rows = table_rows(runs, patterns)
    return format_table(["", *(r.info.run_id[:12] for r in runs)], rows)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "compare",
        help="print chosen MLflow runs side by side",
        description="Print a side-by-side table of MLflow runs (by run id or run name): "
        "model, dataset, backbone, head, beta and test metrics.",
    )
    parser.add_argument("runs", nargs="+", metavar="RUN", help="MLflow run id or run name")
    parser.add_argument(
        "--tracking-uri", default=None, help="default: MLFLOW_TRACKING_URI or <root>/mlflow.db"
    )
    parser.add_argument(
        "--metric",
        action="append",
        default=None,
        metavar="PATTERN",
        help="metric name or shell pattern to show (repeatable; default: test errors)",
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    patterns = args.metric or list(DEFAULT_METRICS)
    # The table is what the user asked for: stdout, under -q too (not a log message).
    print(compare(args.runs, tracking_uri(args.tracking_uri), patterns))
    return 0
