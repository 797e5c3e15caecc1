"""Experiment set-up without a pipeline run: profiles, own-recording labels in the report.

The runs themselves (own recording, `dvc exp run`, remote round trip, plots) are in
tests/test_pipeline.py, on one shared tiny repro.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir

from uwpose import cli
from uwpose.atomic import write_json
from uwpose.config import app_config_dir, register_resolvers

ROOT = Path(__file__).resolve().parents[1]


def paper_command() -> list[str]:
    """The README's `dvc exp run` command of the paper profile, as a shell would split it."""
    readme = (ROOT / "README.md").read_text()
    found = re.search(r"^dvc exp run -n paper(?:.*\\\n)*.*$", readme, flags=re.MULTILINE)
    assert found, "README: no `dvc exp run -n paper ...` command"
    return shlex.split(found.group(0).replace("\\\n", " "))


def resolved_commands(work: Path) -> dict[str, str]:
    """Stage name -> command of the pipeline in ``work``, as DVC resolves dvc.yaml."""
    from dvc.repo import Repo

    repo = Repo.init(str(work), no_scm=True)
    try:
        return {stage.name: stage.cmd for stage in repo.index.stages}
    finally:
        repo.close()


def test_paper_profile_from_the_readme_sets_paper_sizes_on_every_stage(tmp_path: Path):
    from dvc.utils.hydra import apply_overrides

    command = paper_command()
    assert command[:5] == ["dvc", "exp", "run", "-n", "paper"]
    overrides = [command[i + 1] for i, arg in enumerate(command) if arg == "-S"]
    for name in ("dvc.yaml", "params.yaml"):
        shutil.copy2(ROOT / name, tmp_path / name)
    apply_overrides(tmp_path / "params.yaml", overrides)  # what `dvc exp run -S` does
    commands = resolved_commands(tmp_path)
    frames = {"simulator": 14400, "tank1": 3437, "tank2": 4977}
    for scenario, n in frames.items():
        assert f"--frames {n} --size 640x480" in commands[f"generate@{scenario}"]
    assert "--size 256" in commands["normalise@tank1"]
    train = shlex.split(commands["train@poselstm_resnet50-tank1_aug"])
    assert train[:2] == ["uwpose", "train"]
    register_resolvers()
    with initialize_config_dir(config_dir=str(app_config_dir("train")), version_base="1.3"):
        cfg = compose("train", overrides=train[2:])
    assert cfg.data.crop == 224 and cfg.data.batch_size == 64
    assert cfg.model.pretrained == "imagenet" and cfg.loss.beta == 30
    assert cfg.loss.position_units == "normalised"  # the paper's loss (loss=paper)
    assert cfg.trainer.accelerator == "gpu" and cfg.trainer.max_epochs == 300


# A stage that records where uwpose puts a stage's outputs, configs and MLflow runs.
WHERE_STAGE = """\
import json, os
from uwpose import config, tracking
where = {"cwd": os.getcwd(), "root": str(config.project_root()),
         "conf": config.config_source()[1], "mlflow": tracking.tracking_uri()}
json.dump(where, open("where.json", "w"))
"""


def test_a_temp_experiment_writes_into_its_copy_and_logs_to_the_workspace(tmp_path: Path):
    """`dvc exp run --temp` and `dvc queue start` run the stages in a copy of the workspace
    (.dvc/tmp/exps). uwpose's outputs and configs must be the copy's (evaluate wrote its
    reports into the workspace, and the experiment failed), even where UWPOSE_ROOT and the
    editable install name the workspace; the MLflow store stays the workspace's."""
    from test_pipeline import DVC, project_env, run

    work = tmp_path / "ws"
    shutil.copytree(ROOT / "conf", work / "conf")
    (work / "where.py").write_text(WHERE_STAGE)
    (work / "params.yaml").write_text("x: 1\n")
    stage = {"cmd": f"{sys.executable} where.py", "params": ["x"], "outs": ["where.json"]}
    (work / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"where": stage}}))
    env = project_env(work)  # UWPOSE_ROOT=work, as a user may set it
    run(["git", "init", "-q"], work, env)
    run([DVC, "init", "-q"], work, env)
    run(["git", "add", "-A"], work, env)
    run(["git", "commit", "-q", "-m", "init"], work, env)
    run([DVC, "exp", "run", "--temp", "-n", "copy", "-S", "x=2"], work, env)
    assert not (work / "where.json").exists()  # nothing landed in the workspace
    run([DVC, "exp", "apply", "copy"], work, env)
    where = json.loads((work / "where.json").read_text())
    assert Path(where["cwd"]).is_relative_to(work / ".dvc" / "tmp" / "exps"), where
    assert where["root"] == where["cwd"] and where["conf"] == "DVC stage", where
    assert where["mlflow"] == f"sqlite:///{work.resolve() / 'mlflow.db'}", where
    run([DVC, "repro", "--force"], work, env)  # the workspace's own run of the stage
    where = json.loads((work / "where.json").read_text())
    assert where["root"] == str(work.resolve()) and where["conf"] == "DVC stage", where


def _metrics(position_m: float) -> dict:
    block = {"mean": position_m, "median": position_m}
    return {"position_error_m": block, "orientation_error_deg": {"mean": 2.0, "median": 1.5}}


def test_report_takes_datasets_models_and_labels_from_params(tmp_path: Path):
    params = {
        "models": ["posenet_googlenet"],
        "recordings": {"my_dive": {"path": "data/raw/my_dive", "label": "Harbour wall dive"}},
        "datasets": ["tank1", "my_dive"],
    }
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    for dataset, error in (("tank1", 0.05), ("my_dive", 0.125)):
        write_json(
            tmp_path / "eval" / f"posenet_googlenet-{dataset}" / "metrics.json", _metrics(error)
        )
    out = tmp_path / "results.md"
    argv = ["report", "--eval-dir", str(tmp_path / "eval"), "--out", str(out)]
    assert cli.main([*argv, "--params", str(tmp_path / "params.yaml")]) == 0
    rows = [line for line in out.read_text().splitlines() if line.startswith("| ")]
    assert rows[0].startswith("| Dataset | Baseline model (GoogLeNet) |")
    assert "with ResNet-50" not in rows[0]
    assert rows[1].startswith("| Tank 1 | 0.05 m, 2° (median 0.05 m, 1.5°) |")
    assert rows[2].startswith("| Harbour wall dive | 0.125 m, 2° (median 0.125 m, 1.5°) |")


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"datasets": "tank1", "models": ["m"]}, "field 'datasets': expected a list of names, "
         "got 'tank1'"),
        ({"datasets": ["d"], "models": ["m"], "recordings": {"d": {"label": 3}}},
         "field 'recordings.d.label': expected text, got 3"),
        ({"datasets": ["d"], "models": ["m"], "recordings": ["d"]},
         "field 'recordings': expected a mapping, got ['d']"),
    ],
)  # fmt: skip
def test_report_names_the_params_field_that_is_wrong(tmp_path: Path, capsys, params, message):
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    out = tmp_path / "results.md"
    argv = ["report", "--eval-dir", str(tmp_path), "--out", str(out), "--params", str(path)]
    assert cli.main(argv) == 2
    assert capsys.readouterr().err.strip() == f"uwpose report: error: {path}, {message}"
    assert not out.exists()
