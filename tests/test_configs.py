"""Every config option composes: each group of the train app, one option at a time."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from uwpose.config import config_dir, register_resolvers
from uwpose.models.losses import build_loss, position_units
from uwpose.models.regressor import ModelConfig, SelectionConfig

GROUPS = ("model", "loss", "optimizer", "scheduler", "trainer", "callbacks", "logger",
          "experiment", "augmentation")  # fmt: skip


def _options() -> list[tuple[str, str]]:
    root = config_dir()
    return [(g, p.stem) for g in GROUPS for p in sorted((root / g).glob("*.yaml"))]


def _compose(*overrides: str):
    register_resolvers()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose("train", overrides=["run_dir=/tmp/uwpose-run", *overrides])


@pytest.mark.parametrize(("group", "option"), _options())
def test_every_option_composes_and_its_settings_are_valid(group: str, option: str) -> None:
    cfg = _compose(f"{group}={option}")
    resolved = OmegaConf.to_container(cfg, resolve=True)
    build_loss(resolved["loss"])  # the loss settings are accepted
    ModelConfig.from_dict(resolved["model"])
    SelectionConfig.from_dict(resolved["selection"])
    assert resolved["callbacks"]["best_checkpoint"]["monitor"] == "val/score"


def test_defaults_train_on_metres_and_the_paper_loss_on_normalised_units() -> None:
    assert position_units(OmegaConf.to_container(_compose().loss)) == "metric"
    paper = _compose("loss=paper").loss
    assert paper.beta == 30.0 and paper.position_units == "normalised"


def test_cpu224_is_the_demo_recipe_at_the_paper_crop() -> None:
    demo, cpu224 = _compose("experiment=demo"), _compose("experiment=cpu224")
    assert cpu224.data.crop == 224 and cpu224.data.batch_size == demo.data.batch_size
    for key in ("optimizer", "scheduler", "loss", "model"):
        assert cpu224[key] == demo[key], key
    assert cpu224.trainer.gradient_clip_val == demo.trainer.gradient_clip_val


def test_turbidity_study_augmentations_are_options_and_the_reference_is_off() -> None:
    # The study's ratio column compares each augmentation with the first: training on the
    # stored images.
    from uwpose.config import project_root
    from uwpose.turbidity import read_study

    study = read_study(project_root() / "params.yaml")
    enabled = [_compose(f"augmentation={a}").data.augmentation.enabled for a in study.augmentations]
    assert enabled[0] is False and all(enabled[1:]) and len(enabled) > 1
