"""Photometric training augmentation: what each op does, config errors, and that only
training batches change, deterministically in (seed, epoch, batch index)."""

from __future__ import annotations

import copy
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import lightning.pytorch as pl
import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from uwpose.config import app_config_dir, register_resolvers
from uwpose.data import PoseDataModule, parse_augmentation
from uwpose.data.photometric import PhotometricAugmentation, augmentation_generator
from uwpose.normalise import normalise_dataset

PHOTOMETRIC = yaml.safe_load(
    (app_config_dir("train") / "augmentation" / "photometric.yaml").read_text()
)

# Every op on every image, each at the value that changes nothing.
IDENTITY: dict[str, Any] = {
    "colour": {"p": 1.0, "red": [1, 1], "green": [1, 1], "blue": [1, 1]},
    "haze": {
        "p": 1.0,
        "strength": [0, 0],
        "gradient": [0, 0],
        "colour": [0.2, 0.5, 0.5],
        "mean_weight": [0, 0],
    },
    "blur": {"p": 1.0, "sigma": [0, 0]},
    "brightness": {"p": 1.0, "factor": [1, 1]},
    "contrast": {"p": 1.0, "factor": [1, 1]},
    "noise": {"p": 1.0, "sigma": [0, 0]},
}


def only(op: str, **params: Any) -> PhotometricAugmentation:
    """One op on every image (p 1), with ``params`` over its identity values."""
    augmentation = parse_augmentation({op: {**IDENTITY[op], **params}})
    assert augmentation is not None
    return augmentation


def run(augmentation: PhotometricAugmentation, images: torch.Tensor, batch: int = 0):
    return augmentation(images, augmentation_generator(7, 0, batch))


def random_images(n: int = 8, h: int = 24, w: int = 20, seed: int = 0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, 3, h, w), dtype=torch.uint8, generator=generator)


def flat(value: int, n: int = 4, size: int = 16) -> torch.Tensor:
    return torch.full((n, 3, size, size), value, dtype=torch.uint8)


def edge_images(n: int = 8, size: int = 32, column: int = 13) -> torch.Tensor:
    """Dark left, bright textured right of ``column``: one strong vertical edge."""
    images = torch.full((n, 3, size, size), 40, dtype=torch.uint8)
    images[..., column:] = 200 + random_images(n, size, size - column, seed=1) % 30
    return images


def edge_column(images: torch.Tensor) -> torch.Tensor:
    """(B,) column of the strongest horizontal step, averaged over rows and channels."""
    step = images.float().diff(dim=3).abs().mean(dim=(1, 2))
    return step.argmax(dim=1) + 1


def high_frequency(images: torch.Tensor) -> float:
    x = images.float()
    return float(x.diff(dim=2).pow(2).mean() + x.diff(dim=3).pow(2).mean())


def test_the_photometric_profile_keeps_shape_and_dtype_and_changes_every_image() -> None:
    augmentation = parse_augmentation(PHOTOMETRIC)
    assert augmentation is not None
    images = random_images(n=32)
    out = run(augmentation, images)
    assert out.dtype == torch.uint8 and out.shape == images.shape
    changed = (out != images).flatten(1).any(dim=1)
    assert changed.float().mean() > 0.9  # brightness and contrast alone: p 0.8 each


def test_every_op_at_its_identity_value_returns_the_input_exactly() -> None:
    augmentation = parse_augmentation(IDENTITY)
    images = random_images()
    assert torch.equal(run(augmentation, images), images)


def test_disabled_or_absent_is_off() -> None:
    assert parse_augmentation(None) is None
    assert parse_augmentation({"enabled": False}) is None
    assert parse_augmentation({**PHOTOMETRIC, "enabled": False}) is None
    images = random_images()
    assert torch.equal(run(parse_augmentation({"noise": None}), images), images)


def test_same_seed_epoch_and_batch_give_the_same_output_others_differ() -> None:
    augmentation = parse_augmentation(PHOTOMETRIC)
    images = random_images(n=16)

    def out(seed: int, epoch: int, batch: int) -> torch.Tensor:
        return augmentation(images, augmentation_generator(seed, epoch, batch))

    first = out(3, 1, 2)
    assert torch.equal(out(3, 1, 2), first)
    for other in ((3, 1, 3), (3, 2, 2), (4, 1, 2)):
        assert not torch.equal(out(*other), first), other


def test_parameters_are_drawn_per_image() -> None:
    out = run(only("brightness", factor=[0.5, 1.0]), flat(200, n=16))
    means = out.float().mean(dim=(1, 2, 3))
    assert len(set(means.tolist())) >= 12  # of ~100 rounded values: a few may coincide
    some = run(only("brightness", p=0.5, factor=[0.5, 0.5]), flat(200, n=64))
    dimmed = (some[:, 0, 0, 0] == 100).sum()
    assert 16 < dimmed < 48 and torch.all((some == 100) | (some == 200))


def test_the_global_rng_is_not_advanced() -> None:
    augmentation = parse_augmentation(PHOTOMETRIC)
    before = torch.random.get_rng_state()
    run(augmentation, random_images())
    assert torch.equal(torch.random.get_rng_state(), before)


@pytest.mark.parametrize(
    ("op", "params"),
    [
        ("colour", {"red": [0.6, 0.6], "blue": [1.3, 1.3]}),
        ("haze", {"strength": [0.5, 0.5], "gradient": [1, 1], "mean_weight": [0.5, 0.5]}),
        ("blur", {"sigma": [1.0, 1.0]}),
        ("brightness", {"factor": [1.3, 1.3]}),
        ("contrast", {"factor": [0.5, 0.5]}),
        ("noise", {"sigma": [0.05, 0.05]}),
    ],
)
def test_no_op_moves_the_image_content(op: str, params: dict[str, Any]) -> None:
    images = edge_images()
    out = run(only(op, **params), images)
    assert not torch.equal(out, images)
    assert torch.equal(edge_column(out), edge_column(images))


def test_the_whole_profile_leaves_the_edge_where_it_was() -> None:
    images = edge_images(n=32)
    out = run(parse_augmentation(PHOTOMETRIC), images)
    assert torch.equal(edge_column(out), edge_column(images))


def test_brightness_scales_the_mean() -> None:
    images = flat(100)
    assert torch.all(run(only("brightness", factor=[1.3, 1.3]), images) == 130)
    assert torch.all(run(only("brightness", factor=[0.7, 0.7]), images) == 70)


def test_contrast_scales_deviations_from_the_mean() -> None:
    images = random_images()
    out = run(only("contrast", factor=[0.5, 0.5]), images).float()
    x = images.float()
    assert out.std().item() == pytest.approx(0.5 * x.std().item(), rel=0.02)
    assert out.mean().item() == pytest.approx(x.mean().item(), abs=0.5)


def test_colour_gain_is_per_channel() -> None:
    out = run(only("colour", red=[0.5, 0.5], blue=[1.2, 1.2]), flat(100))
    assert torch.all(out[:, 0] == 50) and torch.all(out[:, 1] == 100)
    assert torch.all(out[:, 2] == 120)


def test_haze_pulls_toward_the_veil_and_lowers_contrast() -> None:
    veil = torch.tensor([0.2, 0.6, 0.6]) * 255
    images = random_images() // 4  # dark: mean ~32
    out = run(only("haze", strength=[0.5, 0.5], colour=[0.2, 0.6, 0.6]), images).float()
    x = images.float()
    assert out.mean() > x.mean() + 20
    before = (x.mean(dim=(0, 2, 3)) - veil).abs()
    assert torch.all((out.mean(dim=(0, 2, 3)) - veil).abs() < 0.6 * before)
    assert out.std(dim=(2, 3)).mean() < 0.6 * x.std(dim=(2, 3)).mean()  # within a channel


def test_haze_with_a_gradient_is_strongest_at_the_top() -> None:
    haze = only("haze", strength=[0.5, 0.5], gradient=[1, 1], colour=[1, 1, 1])
    out = run(haze, flat(0, size=11))
    assert torch.all(out[:, :, 0] == 128) and torch.all(out[:, :, -1] == 0)
    assert torch.all(out[:, :, 5] == 64)  # halfway down: half the strength


def test_haze_veil_moves_toward_the_image_mean() -> None:
    images = flat(0).clone()
    images[:, 1] = 200  # green image; veil colour black, pulled half-way to the mean
    haze = only("haze", strength=[1, 1], colour=[0, 0, 0], mean_weight=[0.5, 0.5])
    out = run(haze, images)
    assert torch.all(out[:, 1] == 100) and torch.all(out[:, 0] == 0)


def test_blur_lowers_high_frequency_energy_and_keeps_flat_images() -> None:
    images = random_images()
    out = run(only("blur", sigma=[1.0, 1.0]), images)
    assert high_frequency(out) < 0.3 * high_frequency(images)
    assert out.float().mean().item() == pytest.approx(images.float().mean().item(), abs=1.0)
    assert torch.equal(run(only("blur", sigma=[1.0, 1.0]), flat(77)), flat(77))


def test_noise_raises_the_variance_of_a_flat_image() -> None:
    out = run(only("noise", sigma=[0.02, 0.02]), flat(128, size=64)).float()
    assert out.std().item() == pytest.approx(0.02 * 255, rel=0.1)
    assert out.mean().item() == pytest.approx(128, abs=0.5)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"brightness": {"p": 1, "factor": [1.3, 0.7]}},
         "data.augmentation.brightness.factor: expected [min, max] with 0 < min <= max, "
         "got [1.3, 0.7]"),
        ({"contrast": {"p": 1, "factor": [0, 1]}},
         "data.augmentation.contrast.factor: expected [min, max] with 0 < min <= max"),
        ({"haze": {**IDENTITY["haze"], "strength": [0, 1.5]}},
         "data.augmentation.haze.strength: expected [min, max] with 0 <= min <= max <= 1"),
        ({"haze": {**IDENTITY["haze"], "colour": [0.2, 0.5]}},
         "data.augmentation.haze.colour: expected [r, g, b] with each in [0, 1]"),
        ({"blur": {"p": 1, "sigma": 1.0}},
         "data.augmentation.blur.sigma: expected [min, max] with 0 <= min <= max <= 3, got 1.0"),
        ({"noise": {"p": 1.5, "sigma": [0, 0.1]}},
         "data.augmentation.noise.p: expected a probability in [0, 1], got 1.5"),
        ({"noise": {"sigma": [0, 0.1]}}, "data.augmentation.noise: missing key 'p'"),
        ({"blur": {"p": 1, "sigma": [0, 1], "size": 3}},
         "data.augmentation.blur: unknown key 'size'; expected some of p, sigma"),
        ({"brightnes": {"p": 1, "factor": [1, 1]}},
         "data.augmentation: unknown key 'brightnes'"),
        ({"flip": {"p": 0.5}}, "data.augmentation: unknown key 'flip'"),
        ({"enabled": "yes"}, "data.augmentation.enabled: expected true or false, got 'yes'"),
        ({"enabled": False, "noise": {"p": 2, "sigma": [0, 0]}},
         "data.augmentation.noise.p: expected a probability in [0, 1], got 2"),
    ],
)  # fmt: skip
def test_a_bad_config_names_its_key(config: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError) as error:
        parse_augmentation(config)
    assert str(error.value).startswith(message)


def test_images_must_be_uint8_batches() -> None:
    with pytest.raises(ValueError, match=r"expects uint8 \(B, 3, H, W\) images"):
        run(parse_augmentation(PHOTOMETRIC), random_images().float())


@pytest.mark.parametrize("size", [56, 224])
def test_cost_per_batch_of_32(size: int) -> None:
    """Printed, not asserted (run with -s): a small fraction of a training step.

    One thread, as the train tests run: two spin-wait on a loaded 2-core machine."""
    every = {op: {**params, "p": 1.0} for op, params in PHOTOMETRIC.items() if op != "enabled"}
    images = random_images(n=32, h=size, w=size)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for name, config in (("profile", PHOTOMETRIC), ("every op on every image", every)):
            aug = parse_augmentation(config)
            run(aug, images)  # warm-up
            start = time.perf_counter()
            for i in range(10):
                run(aug, images, batch=i)
            ms = (time.perf_counter() - start) / 10 * 1e3
            print(f"\nphotometric {name}, 32 x 3 x {size} x {size}: {ms:.1f} ms per batch")
    finally:
        torch.set_num_threads(threads)


# The data module in a real Lightning fit.

SEED = 5


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Normalised toy data at 16 px: 12 train (3 batches of 4), 4 val."""
    from conftest import write_toy_dataset

    base = tmp_path_factory.mktemp("photometric")
    source = write_toy_dataset(base / "toy", {"train": 12, "val": 4, "test": 2}, stereo=False)
    normalise_dataset(source, base / "normalised", size=16, workers=1)
    return base / "normalised"


def datamodule(root: Path, augmentation: dict[str, Any] | None = PHOTOMETRIC) -> PoseDataModule:
    return PoseDataModule(root, crop=16, batch_size=4, seed=SEED, augmentation=augmentation)


class Recorder(pl.LightningModule):
    """Trains one weight; records each batch's images by (stage, epoch, batch index)."""

    def __init__(self):
        super().__init__()
        self.weight = torch.nn.Parameter(torch.zeros(()))
        self.seen: dict[tuple[str, int, int], tuple[torch.Tensor, torch.Tensor]] = {}

    def record(self, stage: str, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        key = (stage, self.current_epoch, batch_idx)
        self.seen[key] = (batch["image"].clone(), batch["index"].clone())
        return self.weight * batch["image"].float().mean()

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        return self.record("train", batch, batch_idx)

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self.record("val", batch, batch_idx)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.SGD(self.parameters(), lr=0.01)


def fit(dm: PoseDataModule, epochs: int, ckpt_path: str | None = None, save: Path | None = None):
    model = Recorder()
    trainer = pl.Trainer(
        accelerator="cpu",
        max_epochs=epochs,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
    )
    trainer.fit(model, datamodule=dm, ckpt_path=ckpt_path)
    if save is not None:
        trainer.save_checkpoint(save)
    return model.seen


def stored(dm: PoseDataModule, split: str, indices: torch.Tensor) -> torch.Tensor:
    dataset = dm.split_dataset(split)
    return torch.stack([dataset[int(i)]["image"] for i in indices])


def test_a_fit_augments_training_batches_only_by_seed_epoch_and_batch(tiny: Path) -> None:
    dm = datamodule(tiny)
    seen = fit(dm, epochs=2)
    assert {k[0] for k in seen} == {"train", "val"} and len(seen) == 2 * (3 + 1)
    for (stage, epoch, batch_idx), (images, indices) in seen.items():
        raw = stored(dm, stage, indices)
        assert images.dtype == torch.uint8 and images.shape == (4, 3, 16, 16)
        if stage == "val":
            assert torch.equal(images, raw)
        else:
            expected = dm.augmentation(raw, augmentation_generator(SEED, epoch, batch_idx))
            assert torch.equal(images, expected) and not torch.equal(images, raw)


def test_a_resumed_fit_sees_the_same_augmented_batches(tiny: Path, tmp_path: Path) -> None:
    whole = fit(datamodule(tiny), epochs=2)
    fit(datamodule(tiny), epochs=1, save=tmp_path / "epoch1.ckpt")
    resumed = fit(datamodule(tiny), epochs=2, ckpt_path=str(tmp_path / "epoch1.ckpt"))
    assert {k for k in resumed if k[0] == "train"} == {("train", 1, b) for b in range(3)}
    for key, (images, indices) in resumed.items():
        assert torch.equal(images, whole[key][0]) and torch.equal(indices, whole[key][1])


def test_no_augmentation_by_default_and_outside_training(tiny: Path) -> None:
    batch = {"image": random_images(n=4, h=16, w=16), "index": torch.arange(4)}
    assert datamodule(tiny, augmentation=None).augmentation is None
    dm = datamodule(tiny)
    assert dm.on_after_batch_transfer(batch, 0) is batch  # no trainer
    dm.trainer = SimpleNamespace(training=False, current_epoch=0, global_rank=0)
    assert dm.on_after_batch_transfer(batch, 0) is batch
    dm.trainer = SimpleNamespace(training=True, current_epoch=0, global_rank=0)
    before = torch.random.get_rng_state()
    first = dm.on_after_batch_transfer(batch, 0)["image"]
    second = dm.on_after_batch_transfer(batch, 0)["image"]  # the epoch's next batch
    assert torch.equal(torch.random.get_rng_state(), before)
    assert not torch.equal(first, second)
    assert torch.equal(batch["image"], random_images(n=4, h=16, w=16))  # input untouched


def test_a_bad_config_stops_the_data_module(tiny: Path) -> None:
    bad = copy.deepcopy(PHOTOMETRIC)
    bad["blur"]["sigma"] = [1.0, 0.5]
    with pytest.raises(ValueError, match=r"^data\.augmentation\.blur\.sigma: expected"):
        datamodule(tiny, augmentation=bad)


@pytest.mark.parametrize(("choice", "on"), [("photometric", True), ("none", False)])
def test_hydra_composes_the_augmentation_group(tiny: Path, choice: str, on: bool) -> None:
    register_resolvers()
    with initialize_config_dir(config_dir=str(app_config_dir("train")), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[f"augmentation={choice}", f"data.root={tiny}", "data.crop=16"],
        )
    dm = instantiate(cfg.data)
    assert isinstance(dm, PoseDataModule) and (dm.augmentation is not None) is on
    if on:
        assert list(dm.augmentation.ops) == ["colour", "haze", "blur", "brightness", "contrast",
                                             "noise"]  # fmt: skip
        assert dm.augmentation.ops["noise"]["p"] == 0.5
