"""One image in, one metric pose out: preprocessing, postprocessing and the embedding API.

``uwpose.load(path)`` opens a training checkpoint, an ONNX export or a TorchScript
export and returns a ``Predictor``::

    import uwpose
    model = uwpose.load("models/posenet_googlenet-tank1/best.ckpt")
    pose = model.predict(rgb)          # rgb: uint8 (H, W, 3) RGB, any size
    pose.position, pose.quaternion     # metres; w, x, y, z with w >= 0 (T_wc)
    pose.std                           # checkpoints with model.uncertainty: (6,) calibrated
                                       # std, m and rad (uwpose.calibration); exports: None

For a checkpoint the image goes through evaluation's path exactly: cv2.resize with
INTER_AREA to the normalised size S x S (uwpose.normalised), centre crop (the data
module), then the model (mean/std inside it) and the exact inverse of the position
scaling. An export carries the same steps inside its graph (uwpose.export); its
predictor still resizes with cv2 first, so all three agree with evaluation.

A runtime module: it imports no training dependency at module level. ONNX exports need
only onnxruntime (the base install); checkpoints and TorchScript files need torch
(``uwpose[train]``), imported when one is loaded.
"""

from __future__ import annotations

import json
import warnings
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uwpose import geometry
from uwpose.checkpoint import CROP, IMAGE_SIZE, load_model
from uwpose.errors import CheckpointError, ImageError, InputNotFoundError
from uwpose.export_format import (
    EXTRA_FILE,
    FORMAT_NAME,
    FORMAT_VERSION,
    INPUT_NAME,
    METADATA_KEY,
)
from uwpose.extras import needs_training
from uwpose.normalised import resize_square

# A base install (no training stack) runs ONNX exports only.
ONNX_ADVICE = "; or use an ONNX export of it (`uwpose export --format onnx` where they are)"


@dataclass(frozen=True)
class Pose(geometry.Pose):
    """A predicted camera-to-world pose T_wc: position (m), quaternion w-first, w >= 0.

    ``std``: (6,) calibrated standard deviations of its error, position x y z in the
    world frame (m) and rotation vector x y z in the world frame, R_pred = Exp(eps)
    R_true (rad), a diagonal covariance (uwpose.calibration); None where the model
    predicts none (a model without ``model.uncertainty``, or an export).
    """

    timestamp: float | None = None
    std: np.ndarray | None = None


def check_image(image: Any, where: str = "image") -> np.ndarray:
    """``image`` if it is uint8 (H, W, 3); else an ImageError that says what it is."""
    if not isinstance(image, np.ndarray):
        raise ImageError(f"{where}: expected a numpy array, got {type(image).__name__}")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        raise ImageError(
            f"{where}: grayscale image {image.shape[:2]}; expected a colour RGB image (H, W, 3)"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        channels = f"{image.shape[2]}-channel" if image.ndim == 3 else f"{image.ndim}-D"
        raise ImageError(f"{where}: {channels} image {image.shape}; expected RGB (H, W, 3)")
    if image.dtype != np.uint8:
        raise ImageError(f"{where}: image of dtype {image.dtype}; expected uint8 (0-255)")
    if min(image.shape[:2]) < 2:
        raise ImageError(f"{where}: image {image.shape} is too small; expected at least 2 x 2")
    return image


def decode_image(data: bytes | np.ndarray, where: str) -> np.ndarray:
    """Encoded image bytes -> uint8 RGB (H, W, 3), decoded as normalise decodes them."""
    buffer = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else data
    raw = cv2.imdecode(buffer, cv2.IMREAD_UNCHANGED) if buffer.size else None
    if raw is None:
        raise ImageError(f"{where}: cannot decode image (empty, corrupt or not an image)")
    if raw.dtype != np.uint8:
        raise ImageError(f"{where}: {raw.dtype} image; expected 8-bit colour")
    check_image(raw, where)  # grayscale and 4-channel files are errors, not converted
    # Decoded again as uwpose.normalise decodes training images (IMREAD_COLOR).
    return cv2.cvtColor(cv2.imdecode(buffer, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def read_image(path: str | Path) -> np.ndarray:
    """An image file -> uint8 RGB (H, W, 3)."""
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise ImageError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    return decode_image(data, str(path))


def model_resize(image: np.ndarray, size: int) -> np.ndarray:
    """uint8 RGB (H, W, 3) -> (size, size, 3), as uwpose.normalise resizes training images."""
    return resize_square(image, size)


def model_crop(image: np.ndarray, size: int, crop: int) -> np.ndarray:
    """uint8 RGB (H, W, 3) -> the (crop, crop, 3) network input, as evaluation makes it."""
    resized = model_resize(image, size)
    offset = (size - crop) // 2
    return resized[offset : offset + crop, offset : offset + crop]


class Predictor:
    """Base of the loaded models: ``predict(image) -> Pose`` and ``predict_batch``."""

    def __init__(self, path: Path, metadata: dict[str, Any]):
        self.path = path
        self.metadata = metadata  # model, normalisation, versions

    @property
    def normalisation(self) -> dict[str, Any]:
        return self.metadata["normalisation"]

    def predict(self, image: np.ndarray, timestamp: float | None = None) -> Pose:
        return self.predict_batch([image], None if timestamp is None else [timestamp])[0]

    def predict_batch(
        self, images: Sequence[np.ndarray], timestamps: Sequence[float | None] | None = None
    ) -> list[Pose]:
        checked = [check_image(im, f"image {i}") for i, im in enumerate(images)]
        if not checked:
            return []
        positions, quaternions, stds = self._infer(checked)
        stamps = list(timestamps) if timestamps is not None else [None] * len(checked)
        stds = [None] * len(checked) if stds is None else list(stds)
        poses = []
        for i, (p, q, t, s) in enumerate(zip(positions, quaternions, stamps, stds, strict=True)):
            try:
                poses.append(Pose(p, q, None if t is None else float(t), s))
            except ValueError as exc:  # a NaN or zero output is an error, never a pose
                raise CheckpointError(
                    f"image {i}: the model predicted no valid pose ({exc})"
                ) from None
        return poses

    def _infer(self, images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, Any]:
        """(N, 3) positions, (N, 4) quaternions, (N, 6) standard deviations or None."""
        raise NotImplementedError

    def _graph_input(self, image: np.ndarray) -> np.ndarray:
        """An export's input: resized by cv2 here, so the pose equals the checkpoint's.

        The graph itself takes any size (for callers without cv2); its in-graph
        INTER_AREA can differ from cv2's by one grey level where a pixel falls on .5.
        """
        return np.ascontiguousarray(model_resize(image, int(self.normalisation[IMAGE_SIZE])))


class CheckpointPredictor(Predictor):
    """A Lightning checkpoint, loaded with weights_only safety (uwpose.checkpoint.load_model)."""

    def __init__(self, path: Path, device: str = "cpu"):
        with needs_training(f"{path}: a training checkpoint", ONNX_ADVICE):
            import torch

            from uwpose.models import model_name

        try:
            self.model = load_model(path, torch.device(device))
        except ValueError as exc:
            if str(path) in str(exc):
                raise
            raise CheckpointError(
                f"checkpoint {path}: incompatible with this uwpose ({exc})"
            ) from None
        hparams = self.model.hparams
        metadata = {
            "model": model_name(dict(hparams["model"])),
            "model_format": "checkpoint",
            "normalisation": dict(hparams["normalisation"]),
        }
        super().__init__(path, metadata)

    def _infer(self, images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, Any]:
        import torch

        size, crop = int(self.normalisation[IMAGE_SIZE]), int(self.normalisation[CROP])
        crops = np.stack([model_crop(im, size, crop) for im in images]).transpose(0, 3, 1, 2)
        batch = torch.from_numpy(np.ascontiguousarray(crops)).to(self.model.device)
        with torch.inference_mode():
            position, quaternion, std = self.model.predict_metric_std(batch)
        std = None if std is None else std.cpu().double().numpy()
        return position.cpu().double().numpy(), quaternion.cpu().double().numpy(), std


def check_export_metadata(raw: str | bytes | None, path: Path) -> dict[str, Any]:
    """The embedded metadata of an export, checked to be a format this uwpose reads."""
    if not raw:
        raise CheckpointError(f"{path}: not a uwpose export (no {METADATA_KEY!r} metadata)")
    try:
        metadata = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path}: export metadata is not valid JSON ({exc.msg})") from None
    if metadata.get("format") != FORMAT_NAME:
        raise CheckpointError(f"{path}, metadata field 'format': expected {FORMAT_NAME!r}")
    if metadata.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}, metadata field 'format_version': {metadata.get('format_version')!r}; this "
            f"uwpose reads version {FORMAT_VERSION} (re-export the checkpoint with this version)"
        )
    return metadata


class OnnxPredictor(Predictor):
    """An ONNX export run with onnxruntime (CPU unless ``providers`` say otherwise)."""

    def __init__(self, path: Path, providers: Sequence[str] | None = None, threads: int = 0):
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = threads  # 0: onnxruntime's default (all cores)
        try:
            self.session = ort.InferenceSession(
                str(path), options, providers=list(providers or ["CPUExecutionProvider"])
            )
        except Exception as exc:  # onnxruntime raises its own types for bad files
            reason = str(exc).splitlines()[0][:300]
            raise CheckpointError(f"{path}: cannot load the ONNX model ({reason})") from None
        raw = self.session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        super().__init__(path, check_export_metadata(raw, path))

    def _infer(self, images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, Any]:
        outputs = [self.session.run(None, {INPUT_NAME: self._graph_input(im)}) for im in images]
        # Exports carry the pose only (docs/uncertainty.md): no standard deviations.
        return np.stack([o[0] for o in outputs]), np.stack([o[1] for o in outputs]), None


class TorchScriptPredictor(Predictor):
    """A TorchScript export (trusted files only: TorchScript code runs on load)."""

    def __init__(self, path: Path):
        with needs_training(f"{path}: a TorchScript export", ONNX_ADVICE):
            import torch

        extra = {EXTRA_FILE: ""}
        try:
            with warnings.catch_warnings():  # TorchScript deprecation notice
                warnings.simplefilter("ignore", FutureWarning)
                self.module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        except (RuntimeError, ValueError) as exc:
            reason = str(exc).splitlines()[0][:300]
            raise CheckpointError(f"{path}: cannot load the TorchScript model ({reason})") from None
        super().__init__(path, check_export_metadata(extra[EXTRA_FILE], path))

    def _infer(self, images: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, Any]:
        import torch

        with torch.inference_mode():
            outputs = [self.module(torch.from_numpy(self._graph_input(im))) for im in images]
        return (
            np.stack([p.double().numpy() for p, _ in outputs]),
            np.stack([q.double().numpy() for _, q in outputs]),
            None,
        )


def _is_torchscript(path: Path) -> bool:
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any(name.endswith(f"/extra/{EXTRA_FILE}") for name in archive.namelist())


def load(path: str | Path, device: str = "cpu") -> Predictor:
    """A checkpoint (.ckpt), ONNX (.onnx) or TorchScript export -> a ``Predictor``."""
    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: file not found")
    if path.suffix == ".onnx":
        return OnnxPredictor(path)
    if _is_torchscript(path):
        return TorchScriptPredictor(path)
    return CheckpointPredictor(path, device)
