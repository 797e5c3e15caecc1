"""Progressive resizing of training batches (uwpose.data.progressive, data.progressive)."""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from uwpose.config import app_config_dir, register_resolvers
from uwpose.data import PoseDataModule
from uwpose.data.progressive import MIN_SIDE, ProgressiveResize, parse_progressive
from uwpose.errors import ConfigError
from uwpose.models.backbones import BACKBONES, build_backbone
from uwpose.normalise import normalise_dataset


def test_the_side_grows_linearly_from_scale_times_the_crop_to_the_crop_then_stays() -> None:
    schedule = ProgressiveResize(scale=4 / 7, epochs=6)
    assert [schedule.side(epoch, 56) for epoch in range(10)] == [
        32, 36, 40, 44, 48, 52, 56, 56, 56, 56,
    ]  # fmt: skip
    assert [schedule.side(epoch, 224) for epoch in (0, 3, 6)] == [128, 176, 224]
    assert all(schedule.side(epoch, 57) % 2 == 0 for epoch in range(6))
    assert ProgressiveResize(scale=1.0, epochs=3).side(0, 56) == 56
    assert ProgressiveResize(scale=0.1, epochs=3).side(0, 56) == MIN_SIDE  # never below


def test_the_pixel_fraction_counts_every_epoch() -> None:
    schedule = ProgressiveResize(scale=4 / 7, epochs=6)
    sides = [32, 36, 40, 44, 48, 52] + [56] * 4
    expected = sum(s * s for s in sides) / (10 * 56 * 56)
    assert schedule.pixel_fraction(10, 56) == pytest.approx(expected)
    assert ProgressiveResize(scale=1.0, epochs=6).pixel_fraction(10, 56) == 1.0


def test_resize_keeps_dtype_and_field_of_view() -> None:
    images = torch.zeros(2, 3, 56, 56, dtype=torch.uint8)
    images[:, :, 20:28, 36:44] = 255  # a bright square right of centre, above it
    small = ProgressiveResize(scale=0.5, epochs=2).resize(images, epoch=0)
    assert small.dtype == torch.uint8 and small.shape == (2, 3, 28, 28)
    weights = small[0, 0].double()
    rows, cols = torch.meshgrid(torch.arange(28.0), torch.arange(28.0), indexing="ij")
    centroid = ((weights * rows).sum() / weights.sum(), (weights * cols).sum() / weights.sum())
    # The square's centre (23.5, 39.5) of 56 px is at (11.5, 19.5) of 28 px: scaled, not cut.
    assert centroid[0].item() == pytest.approx(11.5, abs=0.05)
    assert centroid[1].item() == pytest.approx(19.5, abs=0.05)
    flat = torch.full((1, 3, 56, 56), 77, dtype=torch.uint8)
    expected = torch.full((1, 3, 32, 32), 77, dtype=torch.uint8)
    assert torch.equal(ProgressiveResize(4 / 7, 2).resize(flat, 0), expected)


def test_full_size_epochs_return_the_batch_itself() -> None:
    images = torch.randint(0, 256, (2, 3, 56, 56), dtype=torch.uint8)
    assert ProgressiveResize(0.5, 4).resize(images, epoch=4) is images


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"scale": 0.5}, r"^data\.progressive: expected null or \{scale"),
        ({"scale": 0.5, "epochs": 4, "end": 1}, r"^data\.progressive: expected null or"),
        ({"start": 32, "epochs": 4}, r"^data\.progressive: expected null or"),
        ({"scale": 0, "epochs": 4}, r"^data\.progressive\.scale: .*in \(0, 1\], got 0$"),
        ({"scale": 1.5, "epochs": 4}, r"^data\.progressive\.scale: .*got 1\.5$"),
        ({"scale": "half", "epochs": 4}, r"^data\.progressive\.scale: expected"),
        ({"scale": 0.5, "epochs": 0}, r"^data\.progressive\.epochs: expected an integer >= 1"),
        ({"scale": 0.5, "epochs": True}, r"^data\.progressive\.epochs: expected"),
        ([0.5, 4], r"^data\.progressive: expected null or"),
    ],
)
def test_a_bad_config_names_its_key(config: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_progressive(config)


@pytest.mark.parametrize("name", sorted(BACKBONES))
def test_every_backbone_takes_the_smallest_side(name: str) -> None:
    backbone = build_backbone(name).eval()
    with torch.no_grad():
        feature, _ = backbone(torch.rand(1, 3, MIN_SIDE, MIN_SIDE))
    assert feature.shape[0] == 1 and torch.isfinite(feature).all()


# The data module in a real Lightning fit.


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Normalised toy data at 32 px: 8 train (2 batches of 4), 4 val."""
    from conftest import write_toy_dataset

    base = tmp_path_factory.mktemp("progressive")
    source = write_toy_dataset(base / "toy", {"train": 8, "val": 4, "test": 2}, stereo=False)
    normalise_dataset(source, base / "normalised", size=32, workers=1)
    return base / "normalised"


class SizeRecorder(pl.LightningModule):
    """Trains one weight; records each batch's image side by (stage, epoch)."""

    def __init__(self):
        super().__init__()
        self.weight = torch.nn.Parameter(torch.zeros(()))
        self.sides: dict[tuple[str, int], set[int]] = {}

    def record(self, stage: str, batch: dict) -> torch.Tensor:
        images = batch["image"]
        assert images.dtype == torch.uint8 and images.shape[-1] == images.shape[-2]
        self.sides.setdefault((stage, self.current_epoch), set()).add(images.shape[-1])
        return self.weight * images.float().mean()

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self.record("train", batch)

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self.record("val", batch)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.SGD(self.parameters(), lr=0.01)


def test_a_fit_trains_small_first_and_validates_at_full_size(tiny: Path) -> None:
    dm = PoseDataModule(tiny, crop=32, batch_size=4, progressive={"scale": 0.5, "epochs": 2})
    model = SizeRecorder()
    pl.Trainer(
        accelerator="cpu",
        max_epochs=3,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
    ).fit(model, datamodule=dm)
    assert model.sides == {
        ("train", 0): {16}, ("train", 1): {24}, ("train", 2): {32},
        ("val", 0): {32}, ("val", 1): {32}, ("val", 2): {32},
    }  # fmt: skip


@pytest.mark.parametrize(
    ("override", "expected"),
    [(None, None), ("data.progressive={scale:0.5,epochs:3}", ProgressiveResize(0.5, 3))],
)
def test_hydra_composes_data_progressive(tiny: Path, override: str | None, expected) -> None:
    register_resolvers()
    overrides = [f"data.root={tiny}", "data.crop=32"] + ([override] if override else [])
    with initialize_config_dir(config_dir=str(app_config_dir("train")), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    assert instantiate(cfg.data).progressive == expected
