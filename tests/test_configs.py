"""Every option of every group of every Hydra app composes, and what the app builds from
it builds.

The apps, their groups and the options are read from the folders (conf/<app>/ beside
<app>.yaml, and conf/shared on every app's search path), so a new group or option is
checked without an edit here. Train's builders run on each composed config: the
optimiser and the schedule on a tiny nn.Linear, the loss, the model, selection and
augmentation settings, the callbacks, the MLflow logger against a temporary SQLite
store (no run is started), and the Trainer; a Trainer whose accelerator this machine
lacks (gpu, ddp) has its keys checked against Lightning's Trainer signature instead.
Evaluate composes no builder's config: its configs are resolved whole. A misspelt key
in any option fails (test_a_misspelt_key_in_any_group_fails, on a copy of conf/).
"""

from __future__ import annotations

import inspect
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from uwpose import config, tracking
from uwpose.data.photometric import parse_augmentation
from uwpose.models.losses import build_loss, position_units
from uwpose.models.network import ModelConfig
from uwpose.models.regressor import (
    SelectionConfig,
    optimizer_from_config,
    scheduler_from_config,
)

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
# conf/ folders read as plain YAML, not by Hydra: generate's scenarios, scenes and water,
# ingest's, export's, synthesize's, the baselines' and the fusion filter's settings
# (docs/architecture.md, "Configuration").
PLAIN = {"scenarios", "scenes", "water", "ingest", "export", "synthesize", "baselines", "fuse"}
# The settings each app requires (``???``), given so that its configs resolve.
REQUIRED = {
    "train": ["run_dir=/tmp/uwpose-config-test"],
    "evaluate": ["checkpoint=/tmp/uwpose-config-test/best.ckpt", "data.name=tank1"],
}


def apps(conf: Path = CONF) -> list[str]:
    """The folders of conf/ holding a primary config of their own name."""
    return sorted(d.name for d in conf.iterdir() if (d / f"{d.name}.yaml").is_file())


def folder_groups(root: Path) -> dict[str, list[str]]:
    """{group: options} of a search path folder: every folder with YAML below it (a
    nested folder is a nested group, as Hydra reads it); files at its top are not."""
    found: dict[str, list[str]] = {}
    for file in sorted(root.rglob("*.yaml")):
        if file.parent != root:
            found.setdefault(file.parent.relative_to(root).as_posix(), []).append(file.stem)
    return found


def groups(app: str) -> dict[str, list[str]]:
    """The groups an app sees: its own folder's and conf/shared's."""
    return {**folder_groups(CONF / config.SHARED), **folder_groups(CONF / app)}


def _cases() -> Iterator[Any]:
    for app in apps():
        for group, options in groups(app).items():
            for option in options:
                yield pytest.param(app, group, option, id=f"{app}:{group}={option}")


def compose_app(app: str, *overrides: str) -> DictConfig:
    """The app's config with the hydra node (launcher, help) as uwpose would compose it."""
    config.register_resolvers()
    with initialize_config_dir(config_dir=str(config.app_config_dir(app)), version_base="1.3"):
        return compose(app, overrides=[*REQUIRED[app], *overrides], return_hydra_config=True)


def _job(cfg: DictConfig) -> DictConfig:
    """The config the task receives: without the hydra node."""
    job = cfg.copy()
    with open_dict(job):
        del job["hydra"]
    return job


# -- checks of one composed config ----------------------------------------------------------


def check_hydra_node(cfg: DictConfig, group: str) -> None:
    """The hydra/ option picked resolves (a launcher's keys are checked against the
    launcher plugin's schema when it is composed); the help renders."""
    if group == "hydra/launcher":
        launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
        assert inspect.isclass(get_class(launcher["_target_"]))
    assert "paths: default" in cfg.hydra.help.template  # conf/shared listed in --help


def check_paths(job: DictConfig) -> None:
    """Every path resolves; a key nothing reads (no ${paths.KEY} in conf/, nor documented
    for the command line in docs/architecture.md) is a misspelt or a dead one."""
    resolved = OmegaConf.to_container(job.paths, resolve=True)
    used = "\n".join(p.read_text("utf-8") for p in config.config_dir().rglob("*.yaml"))
    used += (ROOT / "docs" / "architecture.md").read_text("utf-8")
    for key, value in resolved.items():
        assert Path(value).is_absolute(), f"paths.{key}: {value}"
        assert re.search(rf"paths\.{key}\b", used), f"paths.{key}: read nowhere"


def check_trainer(job: DictConfig) -> None:
    """Build the Trainer where its accelerator is available, else check its keys against
    the signature of the class it names."""
    import torch

    from uwpose.train import build_trainer, resolve_precision

    trainer = OmegaConf.to_container(job.trainer, resolve=True)
    accelerator = str(trainer.get("accelerator", "auto"))
    if accelerator in ("cpu", "auto") or torch.cuda.is_available():
        build_trainer(job, [], None)
        resolve_precision(str(trainer.get("precision", "auto")), accelerator)
        return
    target = get_class(trainer.pop("_target_"))
    unknown = sorted(set(trainer) - set(inspect.signature(target).parameters))
    assert not unknown, f"trainer: {unknown} are not arguments of {target.__qualname__}"
    instantiate(trainer.get("plugins") or [])


_LOGGERS: dict[str, Any] = {}  # one store and logger per distinct logger config


def check_logger(job: DictConfig, store: Path) -> None:
    """The logger settings are known keys, and an enabled one builds Lightning's
    MLFlowLogger, against a temporary store instead of the configured one (no run)."""
    logger = OmegaConf.to_container(job.logger, resolve=True)
    tracking.check_logger_config(logger)
    key = repr(sorted(logger.items()))
    if logger.get("enabled") and key not in _LOGGERS:
        uri = f"sqlite:///{store / f'mlflow-{len(_LOGGERS)}.db'}"
        # Lightning's MLFlowLogger starts its run on first use (.experiment, .run_id): not here.
        _LOGGERS[key] = tracking.make_logger({**logger, "tracking_uri": uri}, "config-test", {})


def check_train(job: DictConfig, store: Path) -> None:
    """What train.prepare builds from each group, but for the data (its files)."""
    from torch import nn

    from uwpose.train import build_callbacks

    resolved = OmegaConf.to_container(job, resolve=True)
    data = dict(resolved["data"])
    module = get_class(data.pop("_target_"))
    inspect.signature(module).bind(**data)  # a key PoseDataModule does not take: TypeError
    parse_augmentation(data.get("augmentation"))
    ModelConfig.from_dict(resolved["model"])
    SelectionConfig.from_dict(resolved["selection"])
    build_loss(resolved["loss"])
    optimizer = optimizer_from_config(nn.Linear(4, 7), resolved["optimizer"])
    scheduler_from_config(optimizer, resolved.get("scheduler"), steps=100, epochs=10)
    callbacks, best = build_callbacks(job, with_logger=True)
    nodes = {k: v for k, v in (resolved.get("callbacks") or {}).items() if v is not None}
    for name, node in nodes.items():  # build_callbacks skips a node without _target_
        assert "_target_" in node, f"callbacks.{name}: no _target_"
    assert len(callbacks) == len(nodes) and best.monitor == "val/score"
    check_logger(job, store)
    check_trainer(job)


def check_option(app: str, group: str, option: str, store: Path) -> None:
    cfg = compose_app(app, f"{group}={option}")
    if group.startswith("hydra/"):
        check_hydra_node(cfg, group)
    job = _job(cfg)
    OmegaConf.to_container(job, resolve=True, throw_on_missing=True)  # everything resolves
    check_paths(job)
    if app == "train":
        check_train(job, store)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("mlflow")


@pytest.mark.parametrize(("app", "group", "option"), list(_cases()))
def test_every_option_of_every_app_composes_and_builds(
    app: str, group: str, option: str, store: Path
) -> None:
    check_option(app, group, option, store)


# -- the layout: every config has an app that reads it -------------------------------------


def test_the_hydra_apps_are_the_folders_with_a_primary_config() -> None:
    run = {
        m.group(1)
        for p in (ROOT / "src").rglob("*.py")
        for m in re.finditer(r"run_hydra\([^)]*config_name=\"(\w+)\"", p.read_text("utf-8"))
    }
    assert apps() == sorted(config.HYDRA_APPS) == sorted(run)


def test_every_conf_folder_is_an_app_shared_or_plain_yaml() -> None:
    # A group put at conf/<name>/ is seen by no app; it belongs in conf/<app>/ or shared/.
    folders = {d.name for d in CONF.iterdir() if d.is_dir() and d.name != "__pycache__"}
    assert folders == {*config.HYDRA_APPS, config.SHARED, *PLAIN}
    assert not list(CONF.glob("*.yaml")), "a file at conf/'s top is read by no app"


def test_no_group_of_an_app_shadows_a_shared_one() -> None:
    shared = set(folder_groups(CONF / config.SHARED))
    for app in apps():
        both = set(folder_groups(CONF / app)) & shared
        assert not both, f"conf/{app} and conf/shared both hold {sorted(both)}"


def test_each_app_composes_exactly_its_own_groups() -> None:
    # Evaluate sees no train group (the --help of each lists only what it composes).
    assert "model" in groups("train") and "model" not in groups("evaluate")
    with pytest.raises(Exception, match="model"):
        compose_app("evaluate", "model=posenet_googlenet")
    assert compose_app("evaluate").paths.root_dir == compose_app("train").paths.root_dir


# -- the test of the test: a misspelt key in a copy of conf/ fails ---------------------------

# (file under conf/, a key's line as written, the same line misspelt), one per group kind
# and per way of building it.
MISSPELT = [
    ("train/optimizer/sgd.yaml", "momentum: 0.9", "momentun: 0.9"),
    ("train/scheduler/cosine.yaml", "eta_min: 0.0", "eta_mn: 0.0"),
    ("train/trainer/cpu.yaml", "gradient_clip_val: 5.0", "gradient_clip_vale: 5.0"),
    ("train/trainer/gpu.yaml", "benchmark: true", "benchmrk: true"),
    ("train/trainer/ddp.yaml", "use_distributed_sampler: true", "use_distributed_samplr: true"),
    ("train/callbacks/default.yaml", "  mode: min", "  mdoe: min"),
    ("train/callbacks/early_stopping.yaml", "  patience: 10", "  patiense: 10"),
    ("train/logger/mlflow.yaml", "experiment_name: uwpose", "experiment_nme: uwpose"),
    ("train/loss/learned.yaml", "s_q: -3.0", "s_qq: -3.0"),
    ("train/model/posenet_resnet50.yaml", "dropout:", "dropuot:"),
    ("train/data/normalised.yaml", "pin_memory: false", "pin_memroy: false"),
    ("train/augmentation/photometric.yaml", "  strength:", "  strenght:"),
    ("train/experiment/demo.yaml", "  dropout: 0.1", "  droput: 0.1"),
    ("shared/paths/default.yaml", "models_dir:", "modles_dir:"),
    ("shared/hydra/launcher/slurm_gpu.yaml", "mem_gb: 64", "mem_gbb: 64"),
]


def _misspelt_copy(tmp_path: Path, file: str, line: str, wrong: str) -> Path:
    copy = shutil.copytree(CONF, tmp_path / "conf")
    path = copy / file
    text = path.read_text("utf-8")
    assert line in text, f"{file} has no {line!r}: update MISSPELT"
    path.write_text(text.replace(line, wrong, 1), "utf-8")
    return copy


@pytest.mark.parametrize(("file", "line", "wrong"), MISSPELT, ids=[m[0] for m in MISSPELT])
def test_a_misspelt_key_in_any_group_fails(
    file: str, line: str, wrong: str, tmp_path: Path, store: Path, monkeypatch
) -> None:
    copy = _misspelt_copy(tmp_path, file, line, wrong)
    monkeypatch.setenv(config.ENV_CONFIG_DIR, str(copy))
    app, rest = file.split("/", 1)
    app = "train" if app == config.SHARED else app
    group, option = rest.rsplit("/", 1)
    bad = wrong.split(":")[0].strip()
    with pytest.raises(Exception, match=bad):
        check_option(app, group, option.removesuffix(".yaml"), store)


def test_every_group_kind_has_a_misspelling_above() -> None:
    # A new group needs its line in MISSPELT: proof that its check can fail.
    covered = {f.rsplit("/", 1)[0].split("/", 1)[1] for f, _, _ in MISSPELT}
    seen = {g for app in apps() for g in groups(app)} - {"hydra/help"}  # help: no keys
    assert seen <= covered, f"no misspelling tried in {sorted(seen - covered)}"


# -- the recipes ---------------------------------------------------------------------------


def _train(*overrides: str) -> DictConfig:
    return _job(compose_app("train", *overrides))


def test_defaults_train_on_metres_and_the_paper_loss_on_normalised_units() -> None:
    assert position_units(OmegaConf.to_container(_train().loss)) == "metric"
    paper = _train("loss=paper").loss
    assert paper.beta == 30.0 and paper.position_units == "normalised"


def test_cpu224_is_the_demo_recipe_at_the_paper_crop() -> None:
    demo, cpu224 = _train("experiment=demo"), _train("experiment=cpu224")
    assert cpu224.data.crop == 224 and cpu224.data.batch_size == demo.data.batch_size
    for key in ("optimizer", "scheduler", "loss", "model"):
        assert cpu224[key] == demo[key], key
    assert cpu224.trainer.gradient_clip_val == demo.trainer.gradient_clip_val


def test_turbidity_study_augmentations_are_options_and_the_reference_is_off() -> None:
    # The study's ratio column compares each augmentation with the first: training on the
    # stored images.
    from uwpose.turbidity import read_study

    study = read_study(config.project_root() / "params.yaml")
    enabled = [_train(f"augmentation={a}").data.augmentation.enabled for a in study.augmentations]
    assert enabled[0] is False and all(enabled[1:]) and len(enabled) > 1
