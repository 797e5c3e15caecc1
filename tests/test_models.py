"""Models: backbone x head shapes and sizes, the LSTM head, losses, pretrained weights."""

from __future__ import annotations

import urllib.error
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
import torch
import torchvision
from omegaconf import OmegaConf

from uwpose.config import app_config_dir
from uwpose.models import (
    BACKBONES,
    CORNERS,
    HEADS,
    CornerLSTMHead,
    LSTMHead,
    PoseRegressor,
    WeightsError,
    build_backbone,
    build_loss,
    corner_scan_orders,
    hub_cache_path,
    quaternion_distance,
)
from uwpose.models.losses import pose_terms
from uwpose.normalised import PositionScaler

NORMALISATION = {
    "position_min": [-0.2, -0.3, 0.5],
    "position_max": [0.2, 0.3, 0.5],  # z has zero range: only shifted
    "image_mean": [0.3, 0.5, 0.4],
    "image_std": [0.2, 0.25, 0.2],
    "crop": 32,
    "image_size": 40,
    "dataset": "unit",
    "source_fingerprint": "0" * 16,
}

# ImageNet classifier sizes from torchvision's weight metadata, minus the classifier
# layers the backbone drops: the feature extractor's own parameter count.
CLASSIFIER = {
    "googlenet": 1024 * 1000 + 1000,
    "resnet18": 512 * 1000 + 1000,
    "resnet34": 512 * 1000 + 1000,
    "resnet50": 2048 * 1000 + 1000,
    "mobilenet_v3_large": 960 * 1280 + 1280 + 1280 * 1000 + 1000,
    "efficientnet_b0": 1280 * 1000 + 1000,
}
FEATURE_DIM = {
    "googlenet": 1024,
    "resnet18": 512,
    "resnet34": 512,
    "resnet50": 2048,
    "mobilenet_v3_large": 960,
    "efficientnet_b0": 1280,
}


def backbone_parameters(name: str) -> int:
    weights = getattr(torchvision.models, BACKBONES[name].weights_enum).DEFAULT
    return weights.meta["num_params"] - CLASSIFIER[name]


def lstm_parameters(inputs: int, hidden: int) -> int:
    """One direction of nn.LSTM: four gates' input and recurrent weights, two biases each."""
    return 4 * hidden * (inputs + hidden) + 8 * hidden


def head_parameters(head: str, d: int, hidden: int = 256, corner_channels: int = 256) -> int:
    fc = d * 2048 + 2048
    if head == "affine":
        return fc + 2048 * 7 + 7
    if head == "lstm_corners":
        # 1x1 conv d -> corner_channels, four single-direction LSTMs, FC 3 / FC 4.
        conv = d * corner_channels + corner_channels
        return conv + 4 * lstm_parameters(corner_channels, hidden) + 4 * hidden * 7 + 7
    lstm = lambda inputs: 2 * lstm_parameters(inputs, hidden)  # noqa: E731
    return fc + lstm(64) + lstm(32) + 4 * hidden * 7 + 7


def aux_parameters(channels: int) -> int:
    return channels * 128 + 128 + 2048 * 1024 + 1024 + 1024 * 7 + 7


def make(backbone: str = "googlenet", head: str = "affine", **model) -> PoseRegressor:
    return PoseRegressor(
        model={"backbone": backbone, "head": head, **model}, normalisation=NORMALISATION
    )


def images(batch: int, size: int = 32, seed: int = 0) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8, generator=generator)


def test_registry_holds_the_issue_backbones_and_both_heads() -> None:
    # The shape and size test below runs over the registry: it must not shrink silently.
    assert set(BACKBONES) >= set(FEATURE_DIM) and set(HEADS) == {"affine", "lstm", "lstm_corners"}


@pytest.mark.parametrize("head", HEADS)
@pytest.mark.parametrize("backbone", list(BACKBONES))
def test_backbone_head_shapes_and_parameter_counts(backbone: str, head: str) -> None:
    model = make(backbone, head).eval()
    with torch.no_grad():
        position, quaternion = model(images(2))
    assert position.shape == (2, 3) and quaternion.shape == (2, 4)
    assert position.dtype == torch.float32 and quaternion.dtype == torch.float32
    np.testing.assert_allclose(quaternion.norm(dim=1).numpy(), 1.0, atol=1e-6)
    expected = backbone_parameters(backbone) + head_parameters(head, FEATURE_DIM[backbone])
    assert sum(p.numel() for p in model.parameters()) == expected


def test_googlenet_auxiliary_heads_are_switchable_and_train_only() -> None:
    plain = make("googlenet", aux_heads=False)
    with_aux = make("googlenet", aux_heads=True)
    extra = sum(p.numel() for p in with_aux.parameters()) - sum(
        p.numel() for p in plain.parameters()
    )
    assert extra == aux_parameters(512) + aux_parameters(528)  # inception 4a and 4d
    assert len(with_aux._outputs(images(2), with_aux=True)) == 3
    assert len(with_aux.eval()(images(2))) == 2  # forward: the final head only
    # Backbones without inception taps ignore the switch.
    assert len(make("resnet18", aux_heads=True).aux) == 0


def test_lstm_head_is_deterministic_and_works_for_batch_of_one() -> None:
    model = make("resnet18", "lstm").eval()
    batch = images(3, seed=1)
    with torch.no_grad():
        first = model(batch)
        second = model(batch)
        single = model(batch[:1])
    assert torch.equal(first[0], second[0]) and torch.equal(first[1], second[1])
    assert single[0].shape == (1, 3) and single[1].shape == (1, 4)
    torch.testing.assert_close(single[0], first[0][:1], atol=1e-5, rtol=1e-4)
    head = LSTMHead(16, lstm_hidden=8)
    assert head(torch.randn(1, 16))[0].shape == (1, 3)


# -- the corner-scanning LSTM head (lstm_corners) ------------------------------------


def scan_inputs(head: CornerLSTMHead, feature_map: torch.Tensor) -> list[torch.Tensor]:
    """Run ``head`` and return the input sequence each of its four LSTMs received."""
    seen: list[torch.Tensor] = []
    hooks = [
        lstm.register_forward_hook(lambda _m, args, _out: seen.append(args[0].detach()))
        for lstm in head.scans
    ]
    try:
        head(feature_map)
    finally:
        for hook in hooks:
            hook.remove()
    return seen


def test_corner_scans_are_snakes_from_the_four_corners() -> None:
    # A 3 x 4 map whose single channel holds each cell's row-major index:
    #    0  1  2  3
    #    4  5  6  7
    #    8  9 10 11
    expected = [
        [0, 1, 2, 3, 7, 6, 5, 4, 8, 9, 10, 11],  # top-left, along the rows
        [3, 7, 11, 10, 6, 2, 1, 5, 9, 8, 4, 0],  # top-right, down the columns
        [11, 10, 9, 8, 4, 5, 6, 7, 3, 2, 1, 0],  # bottom-right, along the rows
        [8, 4, 0, 1, 5, 9, 10, 6, 2, 3, 7, 11],  # bottom-left, up the columns
    ]
    assert CORNERS == ("top_left", "top_right", "bottom_right", "bottom_left")
    assert [list(order) for order in corner_scan_orders(3, 4)] == expected
    head = CornerLSTMHead(1, channels=None, lstm_hidden=4).eval()
    cells = torch.arange(12, dtype=torch.float32).view(1, 1, 3, 4)
    with torch.no_grad():
        seen = scan_inputs(head, cells)
    assert [seq[0, :, 0].tolist() for seq in seen] == expected
    assert {seq[0, 0, 0].item() for seq in seen} == {0, 3, 11, 8}  # four different corners
    # Every step of every scan goes to a 4-neighbour: a snake never jumps across the map.
    for order in expected:
        steps = [divmod(a, 4) for a in order]
        assert all(abs(r - q) + abs(c - d) == 1 for (r, c), (q, d) in pairwise(steps))


def test_corner_scans_turn_with_the_image() -> None:
    # With the same weights in the four LSTMs, turning a square map a quarter turn
    # clockwise hands each corner's view to the next scan: the final states rotate.
    torch.manual_seed(0)
    head = CornerLSTMHead(3, channels=None, lstm_hidden=5, dropout=0.0).eval()
    for lstm in head.scans[1:]:
        lstm.load_state_dict(head.scans[0].state_dict())
    finals = {}

    def record(index: int):
        return lambda _m, _args, out: finals.__setitem__(index, out[1][0][0].detach())

    for i, lstm in enumerate(head.scans):
        lstm.register_forward_hook(record(i))
    feature_map = torch.zeros(1, 3, 4, 4)
    feature_map[0, :, 0, 0] = torch.tensor([1.0, -2.0, 0.5])  # one non-zero cell: top-left
    with torch.no_grad():
        head(feature_map)
        before = [finals[i] for i in range(4)]
        head(torch.rot90(feature_map, -1, dims=(2, 3)))  # the impulse now at the top-right
        after = [finals[i] for i in range(4)]
    for k in range(4):
        torch.testing.assert_close(after[k], before[(k - 1) % 4])
    # The impulse comes at a different step of each scan (0, 15, 12 and 3 on this 4 x 4
    # map): four different final states.
    assert len({tuple(f.flatten().tolist()) for f in before}) == 4


@pytest.mark.parametrize("crop", [64, 224])
@pytest.mark.parametrize("backbone", list(BACKBONES))
def test_corner_head_shapes_follow_each_backbones_map(backbone: str, crop: int) -> None:
    model = make(backbone, "lstm_corners").eval()
    x = images(1, size=crop, seed=2)
    with torch.no_grad():
        feature_map, _ = model.backbone(model._prepare(x), spatial=True)
        seen = scan_inputs(model.head, feature_map)
        position, quaternion = model(x)
    cells = feature_map.shape[2] * feature_map.shape[3]
    assert feature_map.shape[1] == FEATURE_DIM[backbone]
    assert cells == (4 if crop == 64 else 49)  # stride 32: 2 x 2 and 7 x 7 cells
    assert all(seq.shape == (1, cells, 256) for seq in seen)
    assert position.shape == (1, 3) and quaternion.shape == (1, 4)
    assert torch.all(torch.isfinite(position)) and torch.all(torch.isfinite(quaternion))


@pytest.mark.parametrize("backbone", ["resnet18", "googlenet"])
def test_corner_head_batch_of_one_in_train_and_eval_mode(backbone: str) -> None:
    torch.manual_seed(0)
    model = make(backbone, "lstm_corners", aux_heads=True, dropout=0.1)
    x = images(1, size=64, seed=3)
    model.train()
    outputs = model._outputs(x, with_aux=True)
    assert all(p.shape == (1, 3) and q.shape == (1, 4) for p, q in outputs)
    sum(p.sum() + q.sum() for p, q in outputs).backward()
    for name, param in model.head.named_parameters():
        assert param.grad is not None and torch.all(torch.isfinite(param.grad)), name
    assert any(param.grad.abs().sum() > 0 for param in model.head.scans.parameters())
    model.eval()
    with torch.no_grad():
        position, quaternion = model(x)
    assert position.shape == (1, 3) and quaternion.shape == (1, 4)


def test_corner_head_is_deterministic() -> None:
    model = make("resnet18", "lstm_corners").eval()
    batch = images(3, size=64, seed=4)
    with torch.no_grad():
        first, second = model(batch), model(batch)
        single = model(batch[1:2])
    assert torch.equal(first[0], second[0]) and torch.equal(first[1], second[1])
    torch.testing.assert_close(single[0], first[0][1:2], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(single[1], first[1][1:2], atol=1e-5, rtol=1e-4)


def test_corner_head_settings() -> None:
    model = make("resnet50", "lstm_corners", lstm_hidden=32, corner_channels=None)
    assert model.config.display_name == "poselstm_corners_resnet50"
    assert model.head.reduce is None  # the LSTMs read the 2048 channels themselves
    expected = backbone_parameters("resnet50") + 4 * lstm_parameters(2048, 32) + 4 * 32 * 7 + 7
    assert sum(p.numel() for p in model.parameters()) == expected
    with pytest.raises(ValueError, match="model.corner_channels: expected null or >= 1, got 0"):
        make("resnet18", "lstm_corners", corner_channels=0)


def test_quaternion_distance_is_hemisphere_consistent() -> None:
    q = torch.nn.functional.normalize(torch.randn(5, 4), dim=1)
    torch.testing.assert_close(quaternion_distance(q, -q), torch.zeros(5))
    other = torch.nn.functional.normalize(torch.randn(5, 4), dim=1)
    torch.testing.assert_close(quaternion_distance(q, other), quaternion_distance(q, -other))
    expected = torch.minimum((q - other).norm(dim=1), (q + other).norm(dim=1))
    torch.testing.assert_close(quaternion_distance(q, other), expected)


def test_fixed_and_learned_losses_have_the_paper_values() -> None:
    p_true = torch.zeros(2, 3)
    p_pred = torch.tensor([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])  # distances 5 and 1
    q_true = torch.tensor([[1.0, 0.0, 0.0, 0.0]] * 2)
    q_pred = torch.tensor([[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  # 0 and sqrt 2
    lp, lq = pose_terms(p_pred, q_pred, p_true, q_true)
    assert lp.item() == pytest.approx(3.0)
    assert lq.item() == pytest.approx(np.sqrt(2) / 2)
    fixed = build_loss({"kind": "fixed", "beta": 30.0})
    assert fixed(lp, lq).item() == pytest.approx(3.0 + 30.0 * np.sqrt(2) / 2)
    learned = build_loss({"kind": "learned", "s_x": 0.5, "s_q": -3.0})
    expected = 3.0 * np.exp(-0.5) + 0.5 + np.sqrt(2) / 2 * np.exp(3.0) - 3.0
    assert learned(lp, lq).item() == pytest.approx(expected, rel=1e-6)
    assert {n for n, _ in learned.named_parameters()} == {"s_x", "s_q"}
    with pytest.raises(ValueError, match="loss.kind: unknown loss 'l1'"):
        build_loss({"kind": "l1"})


def test_loss_gradient_is_finite_at_zero_error() -> None:
    p = torch.zeros(2, 3, requires_grad=True)
    q = torch.tensor([[1.0, 0.0, 0.0, 0.0]] * 2, requires_grad=True)
    lp, lq = pose_terms(p, q, p.detach().clone(), q.detach().clone())
    (lp + 30 * lq).backward()
    assert torch.all(torch.isfinite(p.grad)) and torch.all(torch.isfinite(q.grad))


def test_model_normalises_images_inside_and_denormalises_positions_exactly() -> None:
    model = make("resnet18").eval()
    x = images(2)
    prepared = model._prepare(x)
    expected = (x.float() / 255 - torch.tensor([0.3, 0.5, 0.4]).view(1, 3, 1, 1)) / torch.tensor(
        [0.2, 0.25, 0.2]
    ).view(1, 3, 1, 1)
    torch.testing.assert_close(prepared, expected)
    normalised = torch.tensor([[-1.0, 1.0, -1.0], [0.25, -0.5, 0.0]])
    scaler = PositionScaler(
        np.array(NORMALISATION["position_min"]), np.array(NORMALISATION["position_max"])
    )
    metric = model.denormalise(normalised)
    assert metric.dtype == torch.float64
    np.testing.assert_array_equal(metric.numpy(), scaler.inverse(normalised.numpy()))
    position_m, quaternion = model.predict_metric(x)
    with torch.no_grad():
        position, _ = model(x)
    np.testing.assert_array_equal(position_m.numpy(), scaler.inverse(position.numpy()))
    with pytest.raises(TypeError, match="uint8 RGB images"):
        model(x.float())


def test_torch_and_numpy_denormalisation_agree() -> None:
    # One torch definition (uwpose.models.positions), shared by the model and the export,
    # equals PositionScaler.inverse (uwpose.normalised), the zero-range axis included.
    from uwpose.export import build_pipeline
    from uwpose.models.positions import denormalise_positions, position_scaling

    scaler = PositionScaler(
        np.array(NORMALISATION["position_min"]), np.array(NORMALISATION["position_max"])
    )
    minimum, scale = position_scaling(NORMALISATION)
    assert minimum.dtype == scale.dtype == torch.float64
    np.testing.assert_array_equal(minimum.numpy(), scaler.minimum)
    np.testing.assert_array_equal(scale.numpy(), scaler.scale)
    assert scale[2] == 1.0  # zero range: only shifted
    rng = np.random.default_rng(0)
    normalised = torch.tensor(rng.uniform(-1.5, 1.5, (64, 3)), dtype=torch.float32)
    metric = denormalise_positions(normalised, minimum, scale)
    assert metric.dtype == torch.float64
    np.testing.assert_array_equal(metric.numpy(), scaler.inverse(normalised.numpy()))
    np.testing.assert_allclose(scaler.transform(metric.numpy()), normalised.numpy(), atol=1e-6)
    # The exported graph de-normalises with the same buffers as the model.
    model = make("resnet18").eval()
    pipeline = build_pipeline(model)
    for buffers in (pipeline, model):
        assert torch.equal(buffers.position_min, minimum)
        assert torch.equal(buffers.position_scale, scale)


def test_unknown_backbone_and_head_name_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown backbone 'vgg16'.*resnet50.*efficientnet_b0"):
        make("vgg16")
    with pytest.raises(ValueError, match="model.head: unknown head 'mlp'.*affine, lstm"):
        make("resnet18", "mlp")
    with pytest.raises(ValueError, match=r"model: unknown setting\(s\) \['depth'\]"):
        make("resnet18", depth=3)


def test_imagenet_weights_from_a_local_file(tmp_path: Path) -> None:
    reference = torchvision.models.resnet18(weights=None)
    path = tmp_path / "resnet18.pth"
    torch.save(reference.state_dict(), path)
    backbone = build_backbone("resnet18", "imagenet", weights_path=path)
    torch.testing.assert_close(backbone.segments[0][0].weight, reference.conv1.weight)
    torch.testing.assert_close(backbone.segments[0][7][1].bn2.bias, reference.layer4[1].bn2.bias)


def test_imagenet_weights_from_the_torch_hub_cache(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    cached, url = hub_cache_path("googlenet")
    assert cached == tmp_path / "hub" / "checkpoints" / Path(url).name
    reference = torchvision.models.googlenet(weights=None, aux_logits=True, init_weights=True)
    cached.parent.mkdir(parents=True)
    torch.save(reference.state_dict(), cached)  # as torchvision ships it, with aux1/aux2
    backbone = build_backbone("googlenet", "imagenet")
    torch.testing.assert_close(backbone.segments[0][0].conv.weight, reference.conv1.conv.weight)


def test_unreachable_weights_say_which_file_to_put_where(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))

    def offline(*args, **kwargs):
        raise urllib.error.URLError("no network")

    # The download itself cannot be exercised offline; the network is what is replaced.
    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", offline)
    cached, url = hub_cache_path("resnet50")
    with pytest.raises(WeightsError) as info:
        build_backbone("resnet50", "imagenet")
    message = str(info.value)
    assert str(cached) in message and url in message and "model.weights_path" in message


def test_bad_weights_files_are_reported(tmp_path: Path) -> None:
    garbage = tmp_path / "weights.pth"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(WeightsError, match=f"cannot read {garbage}"):
        build_backbone("resnet18", "imagenet", weights_path=garbage)
    with pytest.raises(WeightsError, match="not found"):
        build_backbone("resnet18", "imagenet", weights_path=tmp_path / "missing.pth")
    wrong = tmp_path / "resnet34.pth"
    torch.save(torchvision.models.resnet34(weights=None).state_dict(), wrong)
    with pytest.raises(WeightsError, match="do not fit this backbone"):
        build_backbone("resnet18", "imagenet", weights_path=wrong)


def test_zero_init_residual_starts_blocks_as_identity() -> None:
    backbone = build_backbone("resnet50", zero_init_residual=True)
    assert torch.count_nonzero(backbone.segments[0][4][0].bn3.weight) == 0
    backbone = build_backbone("resnet50")
    assert torch.all(backbone.segments[0][4][0].bn3.weight == 1)


@pytest.mark.parametrize("algorithm", ["norm", "value"])
def test_fused_optimiser_gradients_are_clipped_under_bf16_mixed(algorithm: str) -> None:
    # Lightning refuses to clip for a fused optimiser under mixed precision, bf16 included
    # (no gradient scaler there): the module clips as Lightning does for an unfused one.
    import lightning.pytorch as pl

    model = PoseRegressor(
        model={"backbone": "resnet18"},
        normalisation=NORMALISATION,
        optimizer={"_target_": "torch.optim.Adam", "lr": 1e-3, "fused": True},
    )
    model.trainer = pl.Trainer(
        accelerator="cpu", precision="bf16-mixed", logger=False, enable_checkpointing=False
    )
    optimizer = model.build_optimizer()
    assert optimizer.defaults["fused"] and len(optimizer.param_groups) == 2
    params = list(model.parameters())
    for param in params:
        param.grad = torch.ones_like(param)
    model.configure_gradient_clipping(optimizer, 0.5, algorithm)
    grads = torch.cat([param.grad.flatten() for param in params])
    if algorithm == "norm":
        # from about 3500 (12 M ones) down to 0.5; float32 norms of 12 M values: 1e-3 close
        assert torch.linalg.vector_norm(grads.double()).item() == pytest.approx(0.5, rel=2e-3)
        assert torch.all(grads == grads[0])  # one common factor
    else:
        assert torch.all(grads == 0.5)


CONF = app_config_dir("train")


def test_metric_loss_measures_positions_in_metres_per_axis() -> None:
    # One normalised unit is 0.2 m along x, 0.1 m along y and 0.05 m along z.
    unit = torch.tensor([0.2, 0.1, 0.05])
    p_true = torch.zeros(1, 3)
    q = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    for axis, metres in enumerate(unit.tolist()):
        p_pred = torch.zeros(1, 3)
        p_pred[0, axis] = 1.0  # one normalised unit off along this axis
        lp, _ = pose_terms(p_pred, q, p_true, q, unit)
        assert lp.item() == pytest.approx(metres)
        lp_paper, _ = pose_terms(p_pred, q, p_true, q)
        assert lp_paper.item() == pytest.approx(1.0)  # loss=paper: the same length everywhere


def test_beta_in_words() -> None:
    from uwpose.geometry import metre_equivalent_deg

    # beta 30 on metres: 1 m weighs like 3.82 deg (not 30 deg); beta 3: 38.4 deg.
    assert metre_equivalent_deg(30.0) == pytest.approx(3.82, abs=0.01)
    assert metre_equivalent_deg(3.0) == pytest.approx(38.38, abs=0.01)
    q = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    angle = np.radians(metre_equivalent_deg(3.0))
    turned = torch.tensor([[np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)]], dtype=torch.float32)
    _, lq = pose_terms(q[:, :3], turned, q[:, :3], q)
    assert 3.0 * lq.item() == pytest.approx(1.0, rel=1e-5)  # costs as much as 1 m
    assert metre_equivalent_deg(0.25) == 180.0
    assert metre_equivalent_deg(0.7) == 180.0  # sqrt(2) * 0.7 < 1: no turn costs 1 m
    assert metre_equivalent_deg(0.75) == pytest.approx(167.2, abs=0.1)
    # Per centimetre: beta 0.5 -> 2.29 deg, beta 1 -> 1.15 deg (small angles: 2 cm / beta rad).
    assert metre_equivalent_deg(0.5, 0.01) == pytest.approx(2.292, abs=0.001)
    assert metre_equivalent_deg(1.0, 0.01) == pytest.approx(1.146, abs=0.001)


def test_loss_configs_compose_and_position_units_are_checked() -> None:
    from uwpose.models.losses import position_units

    paper = OmegaConf.load(CONF / "loss" / "paper.yaml")
    metric = OmegaConf.load(CONF / "loss" / "metric.yaml")
    assert position_units(dict(paper)) == "normalised" and paper.beta == 30.0
    assert position_units(dict(metric)) == "metric"
    with pytest.raises(ValueError, match="loss.position_units: expected one of metric, norm"):
        build_loss({"kind": "fixed", "beta": 1.0, "position_units": "feet"})


def test_selection_score_counts_position_and_orientation() -> None:
    from uwpose.models.regressor import SelectionConfig

    pose = SelectionConfig.from_dict({"score": "pose", "view_distance_m": 1.0})
    assert pose.score_of(0.05, 2.0) == pytest.approx(0.05 + np.radians(2.0))
    position = SelectionConfig.from_dict({"score": "position"})
    assert position.score_of(0.05, 2.0) == 0.05
    with pytest.raises(ValueError, match="selection.score: expected pose or position"):
        SelectionConfig.from_dict({"score": "loss"})
    with pytest.raises(ValueError, match="selection.view_distance_m: expected a distance"):
        SelectionConfig.from_dict({"view_distance_m": -1})
    with pytest.raises(ValueError, match="selection: unknown setting"):
        SelectionConfig.from_dict({"monitor": "x"})
