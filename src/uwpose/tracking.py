"""MLflow helpers: where runs go, what they are tagged with, and sweep parent runs.

- Tracking URI: the configured one, else MLFLOW_TRACKING_URI, else
  ``sqlite:///<project root>/mlflow.db`` (MLflow 3 refuses a bare ./mlruns store); in a
  DVC stage the workspace's (``config.workspace_root``), so that a queued or ``--temp``
  experiment's runs stay where the MLflow UI looks, not in the copy DVC deletes.
- Artifacts of a new experiment go beside a SQLite database (``mlartifacts/``), so
  a test's temporary store keeps its artifacts in its own folder; a server decides
  for itself.
- A Hydra multirun creates one parent run (``uwpose.hydra_callbacks.ParentRunCallback``)
  and each trial nests under it with the tag ``mlflow.parentRunId``; the parent's id is
  handed over in a file in the sweep directory, which works for every launcher
  (in-process, submitit local or SLURM) that shares the file system.

mlflow and Hydra are imported inside functions: importing this module stays cheap, and
needs no training dependency (report, compare and turbidity import it to register).
"""

from __future__ import annotations

import json
import os
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from uwpose.config import project_root, workspace_root
from uwpose.errors import ConfigError
from uwpose.markdown import table

ENV_TRACKING_URI = "MLFLOW_TRACKING_URI"
PARENT_RUN_FILE = "mlflow_parent_run.json"
PARENT_TAG = "mlflow.parentRunId"
PARAM_VALUE_LIMIT = 250


def tracking_uri(configured: str | None = None) -> str:
    if configured:
        return str(configured)
    return os.environ.get(ENV_TRACKING_URI) or f"sqlite:///{workspace_root() / 'mlflow.db'}"


def artifact_location(uri: str, configured: str | None = None) -> str | None:
    """Artifact root for a new experiment: beside a SQLite file, else the server's choice."""
    if configured:
        return str(configured)
    if uri.startswith("sqlite:///"):
        return str(Path(uri.removeprefix("sqlite:///")).resolve().parent / "mlartifacts")
    return None


def git_commit(root: Path | None = None) -> str:
    """HEAD commit of the project, with '-dirty' for uncommitted changes; 'unknown' outside git."""
    root = root or project_root()
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return f"{sha}-dirty" if dirty else sha


def source_tags(entry_point: str, commit: str) -> dict[str, str]:
    """MLflow's own source tags, which its UI shows (and links) beside a run: the entry
    point, and ``commit`` (``git_commit()``'s) as a clean sha: the ``git_commit`` tag
    keeps its "-dirty"."""
    tags = {"mlflow.source.name": entry_point, "mlflow.source.type": "LOCAL"}
    if commit != "unknown":
        tags["mlflow.source.git.commit"] = commit.removesuffix("-dirty")
    return tags


def flatten_params(config: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested config -> {'a.b': 'value'}, values cut to MLflow's 250 characters."""
    flat: dict[str, str] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            flat.update(flatten_params(value, prefix=f"{name}."))
        else:
            flat[name] = str(value)[:PARAM_VALUE_LIMIT]
    return flat


def initialise_store(uri: str) -> None:
    """Create a new SQLite store's tables under a lock beside the database file.

    MLflow creates the schema on the first connection; two processes opening the same
    new database at once (two terminals, a parallel Hydra launcher) both try, and one
    dies with "table ... already exists". Holding an flock while one connects first
    makes the other find the tables made. A server store does this itself.
    """
    if not uri.startswith("sqlite:///"):
        return
    import fcntl

    from mlflow import MlflowClient

    database = Path(uri.removeprefix("sqlite:///"))
    database.parent.mkdir(parents=True, exist_ok=True)
    with open(database.parent / f".{database.name}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            MlflowClient(tracking_uri=uri).search_experiments(max_results=1)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


# MLflow 3's UI opens an experiment by this tag's kind: without it a new experiment shows
# the GenAI (traces) overview first; uwpose's are model training.
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}


def get_or_create_experiment(client: Any, name: str, artifacts: str | None) -> str:
    experiment = client.get_experiment_by_name(name)
    if experiment is not None:
        return experiment.experiment_id
    from mlflow.exceptions import MlflowException

    try:
        return client.create_experiment(name, artifact_location=artifacts, tags=EXPERIMENT_KIND)
    except MlflowException:  # created meanwhile by a parallel job of the same sweep
        experiment = client.get_experiment_by_name(name)
        if experiment is None:
            raise
        return experiment.experiment_id


# The keys of the train app's ``logger`` group (conf/train/logger): every one is read with
# a default, so a misspelt key would pass unseen (``enabeld: true`` would log nothing).
LOGGER_KEYS = ("enabled", "experiment_name", "tracking_uri", "artifact_location", "log_checkpoint")


def check_logger_config(logger_config: Mapping[str, Any]) -> None:
    unknown = sorted(set(logger_config) - set(LOGGER_KEYS))
    if unknown:
        raise ConfigError(f"logger: unknown setting(s) {unknown}; known: {', '.join(LOGGER_KEYS)}")


def make_logger(logger_config: Mapping[str, Any], run_name: str, tags: Mapping[str, str]) -> Any:
    """Lightning's MLFlowLogger against the resolved tracking URI and artifact root."""
    from lightning.pytorch.loggers import MLFlowLogger
    from mlflow import MlflowClient

    uri = tracking_uri(logger_config.get("tracking_uri"))
    initialise_store(uri)
    name = str(logger_config.get("experiment_name", "uwpose"))
    artifacts = artifact_location(uri, logger_config.get("artifact_location"))
    get_or_create_experiment(MlflowClient(tracking_uri=uri), name, artifacts)  # tagged
    return MLFlowLogger(
        experiment_name=name,
        run_name=run_name,
        tracking_uri=uri,
        tags=dict(tags),
        artifact_location=artifacts,
        log_model=False,
    )


def sweep_parent_run_id() -> str | None:
    """The parent run of the Hydra multirun this process belongs to, if any."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return None
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode != RunMode.MULTIRUN:
        return None
    marker = Path(hydra_cfg.sweep.dir) / PARENT_RUN_FILE
    if not marker.is_file():
        return None
    return json.loads(marker.read_text(encoding="utf-8"))["run_id"]


# -- sweep summary ------------------------------------------------------------------
SWEEP_SUMMARY_NAME = "sweep_summary.md"
TRIAL_SUMMARY_NAME = "train_summary.json"  # train.SUMMARY_NAME; train imports this module
# (train_summary.json key, column heading, format)
SWEEP_COLUMNS = (
    ("best_val_position_median_m", "val position median (m)", ".4f"),
    ("best_val_orientation_median_deg", "val orientation median (deg)", ".2f"),
    ("val_mean_baseline_position_median_m", "mean-position baseline (m)", ".4f"),
    ("best_epoch", "best epoch", "d"),
    ("best_val_score", "val score (m)", ".4f"),  # what best.ckpt and the sweepers minimise
)


def _trial_key(directory: Path) -> tuple[int, str]:
    name = directory.name
    return (int(name), name) if name.isdigit() else (1 << 30, name)


def sweep_trials(sweep_dir: Path) -> list[dict[str, Any]]:
    """One entry per trial folder of a multirun: its overrides and its train_summary.json.

    A trial without a summary (failed or still running) keeps an empty ``summary``.
    """
    from omegaconf import OmegaConf

    trials = []
    folders = {p.parent.parent for p in sweep_dir.glob("*/.hydra/overrides.yaml")}
    for folder in sorted(folders, key=_trial_key):
        summary_path = folder / TRIAL_SUMMARY_NAME
        summary = json.loads(summary_path.read_text("utf-8")) if summary_path.is_file() else {}
        overrides = [str(o) for o in OmegaConf.load(folder / ".hydra" / "overrides.yaml")]
        trials.append({"trial": folder.name, "overrides": overrides, "summary": summary})
    return trials


def _cell(value: Any, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def sweep_table(trials: list[dict[str, Any]]) -> str:
    """A Markdown table: trial, the overrides that differ between trials, best val errors."""
    if not trials:
        return "(no trials)\n"
    shared = set.intersection(*(set(t["overrides"]) for t in trials)) if len(trials) > 1 else set()
    header = ["trial", "overrides", *(title for _, title, _ in SWEEP_COLUMNS)]
    rows = []
    for trial in trials:
        varying = " ".join(o for o in trial["overrides"] if o not in shared) or "-"
        cells = [_cell(trial["summary"].get(key), fmt) for key, _, fmt in SWEEP_COLUMNS]
        rows.append([trial["trial"], varying, *cells])
    return "\n".join(table(header, rows)) + "\n"
