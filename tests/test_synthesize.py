"""synthesize: novel views from stereo depth, their poses, rejections, quality measures.

The scene of most tests is a fronto-parallel textured plane at depth Z in front of a
rectified pair, where every view is known in closed form: a camera at any pose sees the
plane point where its ray meets z = Z, so the exact image of any offset is one remap of
the texture (the oracle).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.ndimage import correlate1d

from conftest import random_pose_manifest
from uwpose import image_quality
from uwpose.cli import main
from uwpose.dataset import DatasetError, base_metadata, load_dataset, write_dataset
from uwpose.geometry import Pose, canonical_quat
from uwpose.synthesize import (
    StereoRig,
    disparity,
    measure_quality,
    offsets_for,
    oracle_views_dataset,
    settings,
    synthesize_dataset,
    synthesize_pair,
    true_view_poses,
)

W, H, F, Z, B = 128, 96, 80.0, 0.8, 0.08  # disparity F * B / Z = 8 px
K = np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]])
RIG = StereoRig(K, W, H, B)
TEXEL_M = 0.005  # texture resolution on the plane (a pixel covers Z / F = 1 cm of it)


def texture(seed: int = 0) -> np.ndarray:
    """Random colour texture, smooth at the pixel scale (no aliasing between views), on
    2.5 x 2 m of the plane around the optical axis."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.normal(size=(400, 500, 3)).astype(np.float32), (0, 0), 2.0)
    return (noise - noise.mean()) / noise.std() * 45.0 + 128.0


def render_plane(tex: np.ndarray, pose: Pose) -> np.ndarray:
    """Exact image of the plane z = Z (source camera frame) from a camera at ``pose``."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = np.stack([(u - K[0, 2]) / F, (v - K[1, 2]) / F, np.ones_like(u)], -1).reshape(-1, 3)
    rays = pose.rotation.apply(rays)
    s = (Z - pose.position[2]) / rays[:, 2]
    hit = pose.position + rays * s[:, None]
    map_x = (hit[:, 0] / TEXEL_M + tex.shape[1] / 2).reshape(H, W).astype(np.float32)
    map_y = (hit[:, 1] / TEXEL_M + tex.shape[0] / 2).reshape(H, W).astype(np.float32)
    out = cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def plane_pair(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tex = texture(seed)
    left = render_plane(tex, Pose.identity())
    right = render_plane(tex, Pose([B, 0, 0], [1, 0, 0, 0]))
    return tex, left, right


def cfg(*overrides: str) -> dict:
    return settings(["stereo.min_depth_m=0.4", *overrides])


def write_plane_dataset(
    root: Path, train: int = 3, textureless: tuple[int, ...] = (), stereo: bool = True
) -> Path:
    """train pairs of the plane (seeds 0..), one val and one test row."""
    root.mkdir(parents=True)
    rows: dict[str, list] = {k: [] for k in ("ids", "images", "stereo", "splits")}
    rng = np.random.default_rng(7)
    for split, n in (("train", train), ("val", 1), ("test", 1)):
        for i in range(n):
            ident = f"{split}_{i:03d}"
            _, left, right = plane_pair(seed=i + 10 * (split != "train"))
            if split == "train" and i in textureless:
                left = right = np.full_like(left, 128)
            for camera, image in (("left", left), ("right", right)):
                rel = f"images/{camera}/{split}/{ident}.png"
                (root / rel).parent.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(root / rel), image)
            rows["ids"].append(ident)
            rows["images"].append(f"images/left/{split}/{ident}.png")
            rows["stereo"].append(f"images/right/{split}/{ident}.png" if stereo else "")
            rows["splits"].append(split)
    manifest = random_pose_manifest(rows, rng)
    camera = {"width": W, "height": H, "K": K.tolist(), "distortion": [0.0] * 5}
    metadata = base_metadata(
        root.name,
        world_frame="test plane, z up",
        cameras={"left": camera, "right": camera},
        T_lr={"position": [B, 0.0, 0.0], "quaternion": [1.0, 0.0, 0.0, 0.0]},
        provenance={"source": "tests/test_synthesize.py"},
    )
    write_dataset(root, manifest, metadata)
    return root


# ----------------------------------------------------------------------------- geometry


def test_disparity_of_the_plane_is_f_b_over_z_and_left_right_consistent():
    _, left, right = plane_pair()
    grey = [cv2.cvtColor(x, cv2.COLOR_BGR2GRAY) for x in (left, right)]
    d, consistent = disparity(*grey, RIG, cfg()["stereo"])
    assert consistent.mean() > 0.5
    assert abs(float(np.median(d[consistent])) - F * B / Z) < 0.1


@pytest.mark.parametrize("splat, floor_db", [("nearest", 60), ("2x2", 50)])
def test_zero_offset_reproduces_the_source_image(splat, floor_db):
    _, left, right = plane_pair()
    result = synthesize_pair(left, right, RIG, [Pose.identity()], cfg(f"warp.splat={splat}"))
    view = result.views[0]
    assert view is not None and view.hole_fraction == 0.0
    assert view.valid.mean() > 0.5
    # nearest: the very same pixels (inf); 2x2: a neighbour nearer by more than the depth
    # tolerance (stereo noise) takes a few pixels
    assert image_quality.psnr(view.image, left, view.valid) > floor_db
    assert image_quality.psnr(view.image, left) > 40


def test_lateral_offset_of_a_fronto_parallel_plane_shifts_by_its_disparity():
    _, left, right = plane_pair()
    tx = B / 2  # a camera half a baseline to the right sees the plane 4 px further left
    shift = int(round(F * tx / Z))
    offsets = [Pose([tx, 0, 0], [1, 0, 0, 0]), Pose([B, 0, 0], [1, 0, 0, 0])]
    c = cfg("warp.splat=nearest", "reject.max_hole_fraction=1")
    half, full = synthesize_pair(left, right, RIG, offsets, c).views
    valid = half.valid[:, : W - shift]
    assert valid.mean() > 0.5
    expected = left[:, shift:]
    assert image_quality.psnr(half.image[:, : W - shift], expected, valid) > 45
    wrong = left[:, shift - 1 : W - 1]  # one pixel less shift: clearly worse
    assert image_quality.psnr(half.image[:, : W - shift], wrong, valid) < 35
    # a camera one baseline to the right is the right camera
    assert image_quality.psnr(full.image, right, full.valid) > 45


def test_views_match_the_exact_render_of_rotated_and_shifted_poses():
    tex, left, right = plane_pair()
    offsets = offsets_for("frame", 6, cfg())
    result = synthesize_pair(left, right, RIG, offsets, cfg("reject.max_hole_fraction=1"))
    for offset, view in zip(offsets, result.views, strict=True):
        truth = render_plane(tex, offset)
        assert image_quality.psnr(view.image, truth, view.valid) > 30
        assert image_quality.ssim(view.image, truth, view.valid) > 0.9


def test_offsets_stay_inside_the_envelope_and_are_seeded_by_the_source_id():
    c = cfg("envelope.lateral_m=0.01", "envelope.yaw_deg=0", "envelope.roll_deg=0")
    offsets = offsets_for("a", 50, c)
    positions = np.array([o.position for o in offsets])
    assert np.all(np.abs(positions[:, 0]) <= 0.01) and np.abs(positions[:, 0]).max() > 0.008
    assert np.all(np.abs(positions[:, 1]) <= 0.03) and np.all(positions[:, 2] == 0)
    angles = np.array([o.rotation.as_euler("yxz", degrees=True) for o in offsets])
    assert np.allclose(angles[:, [0, 2]], 0) and np.all(np.abs(angles[:, 1]) <= 2.0 + 1e-9)
    again = offsets_for("a", 50, c)
    assert all(
        np.array_equal(x.as_vector(), y.as_vector()) for x, y in zip(offsets, again, strict=True)
    )
    other = offsets_for("b", 50, c)
    assert not np.array_equal(offsets[0].as_vector(), other[0].as_vector())


# ----------------------------------------------------------------------------- the stage


def test_new_rows_have_exact_composed_poses_and_held_out_splits_are_untouched(tmp_path):
    source = write_plane_dataset(tmp_path / "src")
    out = tmp_path / "nvs"
    data, summary = synthesize_dataset(source, out, ["stereo.min_depth_m=0.4", "views_per_pair=3"])
    before = load_dataset(source)
    assert summary["counts"]["pairs"] == 3 and summary["counts"]["views_made"] >= 6
    assert data.views is not None and len(data.views) == summary["counts"]["views_made"]
    index = {ident: i for i, ident in enumerate(data.manifest.ids)}
    for k in range(len(data.views)):
        src, new = index[data.views.source_ids[k]], index[data.views.ids[k]]
        source_pose = Pose(data.manifest.positions[src], data.manifest.quaternions[src])
        offset = Pose(data.views.positions[k], data.views.quaternions[k])
        expected = (source_pose * offset).as_vector()
        np.testing.assert_allclose(data.manifest.positions[new], expected[:3], atol=1e-12)
        np.testing.assert_allclose(data.manifest.quaternions[new], expected[3:], atol=1e-12)
        assert data.manifest.quaternions[new][0] >= 0
        assert data.manifest.splits[new] == "train" and data.manifest.cameras[new] == "left"
        assert data.manifest.timestamps[new] == data.manifest.timestamps[src]
    for split in ("val", "test"):
        a, b = before.split(split), data.split(split)
        assert list(a.ids) == list(b.ids)
        np.testing.assert_array_equal(a.positions, b.positions)
        for rel in a.images:
            assert (source / rel).read_bytes() == (out / rel).read_bytes()
    assert len(data.split("train")) == 3 + len(data.views)
    # the pose list for the oracle renders: the new rows, as generate --poses reads them
    from uwpose.synth.oracle import read_pose_list

    ids, stamps, poses = read_pose_list(out / "nvs_poses.csv")
    rows = [index[i] for i in ids]
    assert ids == list(data.views.ids)
    np.testing.assert_array_equal(poses[:, :3], data.manifest.positions[rows])
    np.testing.assert_allclose(stamps, data.manifest.timestamps[rows], atol=1e-9)
    # the contract holds: a manifest pose that is not the composition is refused
    with open(out / "manifest.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    target = next(r for r in rows if r["id"] == data.views.ids[0])
    target["px"] = str(float(target["px"]) + 1e-3)
    with open(out / "manifest.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    with pytest.raises(DatasetError, match="composed with the offset"):
        load_dataset(out)


def test_no_right_images_is_a_clear_error_and_writes_nothing(tmp_path):
    source = write_plane_dataset(tmp_path / "src", stereo=False)
    out = tmp_path / "nvs"
    with pytest.raises(DatasetError, match="stereo_image.*right image"):
        synthesize_dataset(source, out)
    assert not out.exists()


def test_textureless_pairs_are_counted_and_all_textureless_writes_nothing(tmp_path):
    source = write_plane_dataset(tmp_path / "src", train=2, textureless=(1,))
    data, summary = synthesize_dataset(source, tmp_path / "nvs", ["stereo.min_depth_m=0.4"])
    assert summary["counts"]["pairs_rejected_textureless"] == 1
    assert summary["rejected_pairs"] == ["train_001"]
    assert set(data.views.source_ids) == {"train_000"}
    assert (
        json.loads((tmp_path / "nvs" / "synthesize.json").read_text())["counts"]
        == summary["counts"]
    )
    flat = write_plane_dataset(tmp_path / "flat", train=2, textureless=(0, 1))
    out = tmp_path / "flat_nvs"
    with pytest.raises(DatasetError, match="no view synthesised.*2 with fewer"):
        synthesize_dataset(flat, out, ["stereo.min_depth_m=0.4"])
    assert not out.exists()
    assert not any(p.name.startswith(".flat_nvs") and "tmp" in p.name for p in tmp_path.iterdir())


def test_views_with_too_many_holes_are_rejected_and_counted(tmp_path):
    source = write_plane_dataset(tmp_path / "src", train=1)
    overrides = [
        "stereo.min_depth_m=0.4",
        "views_per_pair=4",
        "envelope.lateral_m=0.2",
        "reject.max_hole_fraction=0.05",
    ]
    with pytest.raises(DatasetError, match="4 views over 5% holes"):
        synthesize_dataset(source, tmp_path / "nvs", overrides)


def test_unknown_setting_is_a_config_error(tmp_path):
    from uwpose.errors import ConfigError

    with pytest.raises(ConfigError, match="envelope.sideways"):
        settings(["envelope.sideways=1"])
    with pytest.raises(ConfigError, match="warp.splat"):
        settings(["warp.splat=3x3"])


def test_synthesis_is_deterministic_and_the_cli_runs_it(tmp_path, capsys):
    source = write_plane_dataset(tmp_path / "src", train=2)
    a, b = tmp_path / "a", tmp_path / "b"
    synthesize_dataset(source, a, ["stereo.min_depth_m=0.4"])
    command = ["synthesize", str(source), "--out", str(b), "--set", "stereo.min_depth_m=0.4"]
    assert main([*command, "--workers", "2"]) == 0  # a process pool: the same bytes
    for name in ("manifest.csv", "views.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    files = sorted(p.relative_to(a) for p in (a / "images" / "nvs").rglob("*.png"))
    assert files and all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def test_quality_against_an_oracle_folder(tmp_path):
    source = write_plane_dataset(tmp_path / "src", train=2)
    first, _ = synthesize_dataset(source, tmp_path / "nvs", ["stereo.min_depth_m=0.4"])
    # The oracle of each view: the exact render of the plane seen from its offset.
    oracle = tmp_path / "oracle"
    (oracle / "images").mkdir(parents=True)
    with open(oracle / "poses.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["id", "image"])
        for ident, src, p, q in zip(
            first.views.ids,
            first.views.source_ids,
            first.views.positions,
            first.views.quaternions,
            strict=True,
        ):
            tex = texture(seed=int(src.split("_")[1]))
            cv2.imwrite(str(oracle / "images" / f"{ident}.png"), render_plane(tex, Pose(p, q)))
            writer.writerow([ident, f"images/{ident}.png"])
    data, summary = synthesize_dataset(
        source, tmp_path / "nvs2", ["stereo.min_depth_m=0.4"], oracle=oracle
    )
    quality = json.loads((tmp_path / "nvs2" / "quality.json").read_text())
    assert quality["views"] == len(first.views)
    assert quality["median"]["psnr_valid"] > 30
    assert quality["median"]["ssim_valid"] > 0.9
    assert quality["median"]["psnr_image"] <= quality["median"]["psnr_valid"] + 1e-9
    assert summary["quality"] == quality["median"]
    again = measure_quality(data, oracle)
    assert again["median"] == quality["median"]


def write_recording(root: Path, data, shift: np.ndarray | None) -> Path:
    """A generator's recording of ``data``'s training frames: scenario.json and, with
    ``shift``, ground_truth/train.csv whose exact poses are the labels moved by ``shift``
    (the labels then carry a known tracking error); without it the labels are exact."""
    root.mkdir(parents=True)
    poses = {"ingested": "exact: the labels"}
    if shift is not None:
        poses = {"ingested": "measured", "ground_truth": "exact: ground_truth/<pass>.csv"}
        train = data.split("train")
        (root / "ground_truth").mkdir()
        with open(root / "ground_truth" / "train.csv", "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["timestamp", "px", "py", "pz", "qw", "qx", "qy", "qz"])
            for i in range(len(train)):
                if "_nvs" in train.ids[i]:
                    continue
                writer.writerow(
                    [
                        f"{train.timestamps[i]:.9f}",
                        *(train.positions[i] + shift),
                        *train.quaternions[i],
                    ]
                )
    (root / "scenario.json").write_text(json.dumps({"poses": poses}))
    return root


def test_true_view_poses_compose_the_ground_truth_not_the_noisy_label(tmp_path):
    source = write_plane_dataset(tmp_path / "src", train=2)
    shift = np.array([0.004, -0.002, 0.003])
    raw = write_recording(tmp_path / "raw", load_dataset(source), shift)
    data, summary = synthesize_dataset(
        source, tmp_path / "nvs", ["stereo.min_depth_m=0.4"], recording=raw
    )
    index = {ident: i for i, ident in enumerate(data.manifest.ids)}
    ids, stamps, poses = true_view_poses(data, raw)
    assert ids == list(data.views.ids) and summary["true_poses"]["recording"] == str(raw)
    for k, (ident, pose) in enumerate(zip(ids, poses, strict=True)):
        src = index[data.views.source_ids[k]]
        truth = Pose(data.manifest.positions[src] + shift, data.manifest.quaternions[src])
        expected = truth * Pose(data.views.positions[k], data.views.quaternions[k])
        np.testing.assert_allclose(pose.as_vector(), expected.as_vector(), atol=1e-9)
        # the label is the ingested pose composed: off by the rotated shift, here |shift|
        label = data.manifest.positions[index[ident]]
        assert np.linalg.norm(pose.position - label) == pytest.approx(np.linalg.norm(shift))
        assert stamps[k] == pytest.approx(data.manifest.timestamps[src])
    from uwpose.synth.oracle import read_pose_list

    listed, _, table = read_pose_list(tmp_path / "nvs" / "nvs_true_poses.csv")
    assert listed == ids
    np.testing.assert_allclose(table[:, :3], [p.position for p in poses], atol=1e-12)
    # a recording whose ingested poses are exact: the labels themselves
    exact = write_recording(tmp_path / "raw_exact", data, None)
    _, _, same = true_view_poses(data, exact)
    np.testing.assert_allclose(
        [p.position for p in same], data.manifest.positions[[index[i] for i in ids]], atol=1e-12
    )
    # a frame the ground truth lacks is named, as is a folder that is no recording
    gt = raw / "ground_truth" / "train.csv"
    gt.write_text("\n".join(gt.read_text().splitlines()[:2]) + "\n")
    with pytest.raises(DatasetError, match="train.csv: no row at the stamp"):
        true_view_poses(data, raw)
    with pytest.raises(DatasetError, match="no scenario.json"):
        synthesize_dataset(source, tmp_path / "nvs2", recording=tmp_path / "src")
    assert not (tmp_path / "nvs2").exists()


def test_oracle_views_replace_the_view_images_and_keep_rows_labels_and_views(tmp_path):
    source = write_plane_dataset(tmp_path / "src", train=2)
    nvs, _ = synthesize_dataset(source, tmp_path / "nvs", ["stereo.min_depth_m=0.4"])
    oracle = tmp_path / "oracle"
    (oracle / "images").mkdir(parents=True)
    renders = {}
    with open(oracle / "poses.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["id", "image"])
        for ident, src, p, q in zip(
            nvs.views.ids,
            nvs.views.source_ids,
            nvs.views.positions,
            nvs.views.quaternions,
            strict=True,
        ):
            renders[ident] = render_plane(texture(seed=int(src.split("_")[1])), Pose(p, q))
            cv2.imwrite(str(oracle / "images" / f"{ident}.png"), renders[ident])
            writer.writerow([ident, f"images/{ident}.png"])
    out = tmp_path / "oracle_views"
    assert (
        main(
            ["synthesize", str(tmp_path / "nvs"), "--out", str(out), "--oracle-images", str(oracle)]
        )
        == 0
    )
    data = load_dataset(out)
    assert data.name == "src_nvs_oracle"  # the synthesised name + _oracle
    assert "oracle_images" in data.metadata["provenance"]
    assert list(data.manifest.ids) == list(nvs.manifest.ids)
    np.testing.assert_array_equal(data.manifest.positions, nvs.manifest.positions)
    np.testing.assert_array_equal(data.manifest.quaternions, nvs.manifest.quaternions)
    assert list(data.manifest.splits) == list(nvs.manifest.splits)
    np.testing.assert_array_equal(data.views.positions, nvs.views.positions)
    views = set(nvs.views.ids)
    for ident, rel in zip(data.manifest.ids, data.manifest.images, strict=True):
        image = cv2.imread(str(out / rel))
        if ident in views:  # the exact render, and not the warped view it replaced
            np.testing.assert_array_equal(image, renders[ident])
            assert not np.array_equal(image, cv2.imread(str(tmp_path / "nvs" / rel)))
        else:  # recorded rows: untouched
            assert (out / rel).read_bytes() == (tmp_path / "nvs" / rel).read_bytes()
    # every view needs its render; a source without views.csv is refused; nothing written
    lines = (oracle / "poses.csv").read_text().splitlines()
    (oracle / "poses.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(DatasetError, match="no render of 1 of the"):
        oracle_views_dataset(tmp_path / "nvs", tmp_path / "again", oracle)
    with pytest.raises(DatasetError, match="no views.csv"):
        oracle_views_dataset(source, tmp_path / "again", oracle)
    assert not (tmp_path / "again").exists()


# ----------------------------------------------------------------------------- PSNR, SSIM


def reference_ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Wang et al.'s SSIM written out with scipy: normalised 11-tap Gaussian (sigma 1.5),
    mirror borders, population statistics, mean over channels and the inner pixels."""
    taps = np.exp(-((np.arange(11) - 5.0) ** 2) / (2 * 1.5**2))
    taps /= taps.sum()

    def blur(x):
        return correlate1d(
            correlate1d(x, taps, axis=0, mode="reflect"), taps, axis=1, mode="reflect"
        )

    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    values = []
    for ch in range(a.shape[-1]):
        x, y = a[..., ch].astype(np.float64), b[..., ch].astype(np.float64)
        mx, my = blur(x), blur(y)
        vx, vy, cxy = blur(x * x) - mx**2, blur(y * y) - my**2, blur(x * y) - mx * my
        s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
        values.append(s[5:-5, 5:-5])
    return float(np.mean(values))


def test_ssim_and_psnr_known_values():
    rng = np.random.default_rng(3)
    a = cv2.GaussianBlur(rng.integers(0, 256, (40, 50, 3), dtype=np.uint8), (0, 0), 1.0)
    b = np.clip(a.astype(int) + rng.integers(-30, 31, a.shape), 0, 255).astype(np.uint8)
    assert image_quality.ssim(a, a) == pytest.approx(1.0)
    assert image_quality.ssim(a, b) == pytest.approx(reference_ssim(a, b), abs=1e-9)
    assert 0.2 < image_quality.ssim(a, b) < 0.95
    # constant images: the structure and contrast terms are 1, luminance is closed form
    c1 = (0.01 * 255) ** 2
    flat_a, flat_b = np.full((20, 20, 3), 100, np.uint8), np.full((20, 20, 3), 150, np.uint8)
    expected = (2 * 100 * 150 + c1) / (100**2 + 150**2 + c1)
    assert image_quality.ssim(flat_a, flat_b) == pytest.approx(expected, rel=1e-9)
    # PSNR: a difference of 5 grey levels everywhere
    assert image_quality.psnr(flat_a, flat_a + 5) == pytest.approx(10 * math.log10(255**2 / 25))
    mask = np.zeros((20, 20), bool)
    mask[:5] = True
    changed = flat_a.copy()
    changed[10:] = 0
    assert image_quality.psnr(changed, flat_a, mask) == math.inf


def test_ssim_agrees_with_torchmetrics():
    torch = pytest.importorskip("torch")
    metrics = pytest.importorskip("torchmetrics.functional")
    rng = np.random.default_rng(4)
    a = cv2.GaussianBlur(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), (0, 0), 1.5)
    b = cv2.GaussianBlur(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), (0, 0), 0.7)
    b = cv2.addWeighted(a, 0.7, b, 0.3, 0)
    as_tensor = lambda x: torch.from_numpy(x).permute(2, 0, 1)[None].double()  # noqa: E731
    theirs = metrics.structural_similarity_index_measure(
        as_tensor(a), as_tensor(b), data_range=255.0, kernel_size=11, sigma=1.5
    )
    # torchmetrics also averages the border pixels (whose windows leave the image)
    assert image_quality.ssim(a, b) == pytest.approx(float(theirs), abs=1e-2)


# ----------------------------------------------------------------------------- oracle


def test_generate_poses_renders_the_recording_at_its_own_poses(tmp_path):
    """The oracle renders a recorded frame's exact pose like the recording (lossless PNG,
    same water and caustics time; only the recording's sensor noise and specks differ),
    and a pose 10 cm to the side clearly differently."""
    raw = tmp_path / "sim"
    args = ["--frames", "40", "--size", "64x48", "--seed", "1"]
    assert main(["generate", "simulator", "--out", str(raw), *args, "--no-preview"]) == 0
    mav = raw / "train" / "mav0"
    lines = (mav / "state_groundtruth_estimate0" / "data.csv").read_text().splitlines()[1:]
    picks = [lines[k].split(",")[:8] for k in (0, 7, 14)]  # ns stamps: exact as text
    poses = tmp_path / "poses.csv"
    with open(poses, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["id", "timestamp", "px", "py", "pz", "qw", "qx", "qy", "qz"])
        for stamp, *values in picks:
            pose = Pose([float(v) for v in values[:3]], [float(v) for v in values[3:]])
            side = pose * Pose([0.1, 0, 0], [1, 0, 0, 0])
            for ident, p in ((stamp, pose), (f"{stamp}_side", side)):
                writer.writerow([ident, f"{int(stamp) / 1e9:.9f}", *p.as_vector().tolist()])
    oracle = tmp_path / "oracle"
    assert main(["generate", "simulator", "--out", str(oracle), *args, "--poses", str(poses)]) == 0
    with open(oracle / "poses.csv", newline="") as handle:
        table = {r["id"]: r for r in csv.DictReader(handle)}
    for ident, *_ in picks:
        assert table[ident]["pass"] == "train" and table[ident]["frame"] != ""
        recorded = cv2.imread(str(mav / "cam0" / "data" / f"{ident}.png"))
        same = cv2.imread(str(oracle / table[ident]["image"]))
        side = cv2.imread(str(oracle / table[f"{ident}_side"]["image"]))
        assert image_quality.psnr(recorded, same) > 28
        assert image_quality.psnr(recorded, side) < image_quality.psnr(recorded, same) - 3


def test_tum_pose_lists_are_read_scalar_last(tmp_path):
    from uwpose.synth.oracle import read_pose_list
    from uwpose.trajectory_io import read_tum, write_tum

    poses = np.array([[0.1, 0.2, 0.3, *canonical_quat([0.9, 0.1, -0.2, 0.3])],
                      [1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0]])  # fmt: skip
    path = tmp_path / "poses.tum"
    write_tum(path, np.array([1.5, 2.5]), poses)
    stamps, back = read_tum(path)
    np.testing.assert_allclose(stamps, [1.5, 2.5])
    np.testing.assert_allclose(back, poses, atol=1e-9)
    ids, stamps, listed = read_pose_list(path)
    assert ids == ["000000", "000001"]
    np.testing.assert_allclose(listed, poses, atol=1e-9)
    path.write_text("1.0 2.0 3.0\n")
    from uwpose.errors import InputError

    with pytest.raises(InputError, match="line 1: expected 8 numbers"):
        read_tum(path)


def test_an_unrectified_calibration_is_refused_before_any_work(tmp_path):
    source = write_plane_dataset(tmp_path / "src", train=1)
    meta = json.loads((source / "metadata.json").read_text())
    meta["T_lr"]["quaternion"] = list(canonical_quat([0.999, 0.0, 0.04, 0.0]))
    (source / "metadata.json").write_text(json.dumps(meta))
    out = tmp_path / "nvs"
    with pytest.raises(DatasetError, match="field 'T_lr': expected rotation identity"):
        synthesize_dataset(source, out)
    meta["T_lr"]["quaternion"] = [1.0, 0.0, 0.0, 0.0]
    meta["cameras"]["right"]["K"][0][0] = F + 5
    (source / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="one K for both cameras"):
        synthesize_dataset(source, out)
    assert not out.exists()
