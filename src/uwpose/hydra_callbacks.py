"""Hydra callbacks of a multirun (conf/train/train.yaml ``hydra.callbacks``).

- ``ParentRunCallback``: one MLflow parent run per multirun; each trial nests under it
  (uwpose.tracking, ``sweep_parent_run_id``).
- ``SweepSummaryCallback``: the table of trials x best validation errors at the end.

Hydra's ``Callback`` base class is imported at module level, so these live apart from
uwpose.tracking, which verbs without the training dependencies import.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback

from uwpose.tracking import (
    PARENT_RUN_FILE,
    SWEEP_SUMMARY_NAME,
    artifact_location,
    get_or_create_experiment,
    initialise_store,
    sweep_table,
    sweep_trials,
    tracking_uri,
)


class ParentRunCallback(Callback):
    """Hydra callback: one MLflow parent run per multirun, finished when the sweep ends."""

    def __init__(self) -> None:
        self.client: Any = None
        self.run_id: str | None = None

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        from mlflow import MlflowClient

        logger_cfg = config.get("logger") or {}
        if not logger_cfg.get("enabled", False):
            return  # tracking switched off (logger=none)
        uri = tracking_uri(logger_cfg.get("tracking_uri"))
        initialise_store(uri)
        self.client = MlflowClient(tracking_uri=uri)
        experiment = get_or_create_experiment(
            self.client,
            str(logger_cfg.get("experiment_name", "uwpose")),
            artifact_location(uri, logger_cfg.get("artifact_location")),
        )
        sweep_dir = Path(config.hydra.sweep.dir)
        overrides = " ".join(config.hydra.overrides.task)
        run = self.client.create_run(
            experiment,
            run_name=f"sweep-{sweep_dir.name}",
            tags={"uwpose.sweep_dir": str(sweep_dir), "uwpose.overrides": overrides[:5000]},
        )
        self.run_id = run.info.run_id
        sweep_dir.mkdir(parents=True, exist_ok=True)
        from uwpose.atomic import write_json

        write_json(sweep_dir / PARENT_RUN_FILE, {"run_id": self.run_id, "tracking_uri": uri})

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        if self.client is None or self.run_id is None:
            return
        self.client.set_terminated(self.run_id, "FINISHED")


class SweepSummaryCallback(Callback):
    """Hydra callback: at the end of a multirun, print a table of trials x best val errors,
    write it to ``<sweep dir>/sweep_summary.md`` and log it to the sweep's parent run.

    Hydra ends callbacks in reverse order: listed after ``ParentRunCallback``, this runs
    while the parent run is still open.
    """

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        from uwpose.atomic import atomic_file

        sweep_dir = Path(str(config.hydra.sweep.dir))
        table = sweep_table(sweep_trials(sweep_dir))
        # The sweep's result table, like `uwpose compare`'s: stdout, not the log (whose
        # handlers here are still those of the last trial's run folder).
        print(f"sweep {sweep_dir}:\n{table}", end="")
        with atomic_file(sweep_dir / SWEEP_SUMMARY_NAME) as handle:
            handle.write(table)
        marker = sweep_dir / PARENT_RUN_FILE
        if marker.is_file():
            from mlflow import MlflowClient

            parent = json.loads(marker.read_text(encoding="utf-8"))
            client = MlflowClient(tracking_uri=parent["tracking_uri"])
            client.log_artifact(parent["run_id"], str(sweep_dir / SWEEP_SUMMARY_NAME))
