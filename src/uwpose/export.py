"""The export verb: a checkpoint -> a self-contained ONNX or TorchScript pose model.

``uwpose export --checkpoint CKPT --format onnx|torchscript --out FILE`` writes a
model that takes one raw RGB image, uint8 (H, W, 3) of any size, and returns the
metric pose: ``position`` float64 (3,) in metres and ``quaternion`` float32 (4,)
w-first with w >= 0 (T_wc, docs/architecture.md "Export contract"). The resize,
centre crop, image normalisation and position de-normalisation of evaluation are in
the graph, so nothing but the file is needed on the vehicle.

The in-graph resize is OpenCV's INTER_AREA written as two matrix products: output
pixel i averages the source pixels under [i * H / S, (i + 1) * H / S), each weighted
by its overlap. This is cv2.resize(INTER_AREA) whenever both axes shrink or both
grow (cv2 uses another rule when one axis shrinks and the other grows); the result
is rounded to uint8 as cv2 rounds. Only the rows and columns of the centre crop are
computed. The metadata (normalisation, model, uwpose and format version) is stored
in ONNX ``metadata_props`` and in the TorchScript extra file ``uwpose.json``.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from uwpose import __version__
from uwpose.atomic import atomic_file

FORMAT_NAME = "uwpose-export"
FORMAT_VERSION = 1
METADATA_KEY = "uwpose"  # ONNX metadata_props key / TorchScript extra file stem
EXTRA_FILE = "uwpose.json"
FORMATS = ("onnx", "torchscript")
INPUT_NAME = "image"
OUTPUT_NAMES = ("position", "quaternion")


def export_metadata(model, fmt: str, quantize: str | None = None) -> dict[str, Any]:
    """What a loader needs to check and describe an exported file."""
    from uwpose.models import model_name

    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "model_format": fmt,
        "uwpose_version": __version__,
        "model": model_name(dict(model.hparams["model"])),
        "model_config": dict(model.hparams["model"]),
        "normalisation": dict(model.hparams["normalisation"]),
        "quantize": quantize,
        "input": {"name": INPUT_NAME, "dtype": "uint8", "shape": ["H", "W", 3], "channels": "RGB"},
        "outputs": {
            "position": "float64 (3,), metres, camera centre in the world frame (T_wc)",
            "quaternion": "float32 (4,), w x y z, unit, w >= 0, camera-to-world",
        },
    }


def _pipeline_class():
    """The nn.Module class of the exported graph (defined lazily: torch is heavy)."""
    import torch
    from torch import nn

    def area_weights(n_in: int, n_out: int, start: int, count: int) -> torch.Tensor:
        """(count, n_in) INTER_AREA weights of output pixels start .. start + count."""
        scale = n_in / n_out  # no float(): it would fix a dynamic size in torch.export
        i = torch.arange(start, start + count, dtype=torch.float32).unsqueeze(1)
        j = torch.arange(n_in, dtype=torch.float32).unsqueeze(0)
        lo, hi = i * scale, (i + 1.0) * scale
        overlap = torch.minimum(j + 1.0, hi) - torch.maximum(j, lo)
        return torch.clamp(overlap, min=0.0) / scale

    class ExportPipeline(nn.Module):
        """uint8 (H, W, 3) RGB -> metric position float64 (3,), unit quaternion (4,)."""

        def __init__(self, network: nn.Module, normalisation: dict[str, Any]):
            super().__init__()
            self.network = network  # uint8 (1, 3, crop, crop) -> (normalised p, unit q)
            self.size = int(normalisation["image_size"])
            self.crop = int(normalisation["crop"])
            self.offset = (self.size - self.crop) // 2
            lo = torch.tensor(normalisation["position_min"], dtype=torch.float64)
            hi = torch.tensor(normalisation["position_max"], dtype=torch.float64)
            span = hi - lo
            scale = torch.where(span > 1e-9, span / 2.0, torch.ones_like(span))
            self.register_buffer("position_min", lo)
            self.register_buffer("position_scale", scale)

        def crop_image(self, image: torch.Tensor) -> torch.Tensor:
            """uint8 (H, W, 3) -> the uint8 (1, 3, crop, crop) network input."""
            height, width = image.shape[0], image.shape[1]
            rows = area_weights(height, self.size, self.offset, self.crop)
            cols = area_weights(width, self.size, self.offset, self.crop)
            planes = image.permute(2, 0, 1).to(torch.float32)  # (3, H, W)
            resized = torch.matmul(torch.matmul(rows, planes), cols.t())
            return torch.clamp(torch.round(resized), 0.0, 255.0).to(torch.uint8).unsqueeze(0)

        def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            position, quaternion = self.network(self.crop_image(image))
            metric = (position[0].to(torch.float64) + 1.0) * self.position_scale
            q = quaternion[0]
            q = torch.where(q[0] < 0.0, -q, q)
            return metric + self.position_min, q

    return ExportPipeline


def build_pipeline(model):
    """The exportable module around an eval-mode PoseRegressor."""
    return _pipeline_class()(model.eval(), dict(model.hparams["normalisation"])).eval()


def example_image(model):
    """A raw uint8 image of the normalised size, as the graph would see from a camera."""
    import torch

    size = int(model.hparams["normalisation"]["image_size"])
    generator = torch.Generator().manual_seed(0)
    return torch.randint(0, 256, (size, size, 3), dtype=torch.uint8, generator=generator)


def _set_metadata(proto, metadata: dict[str, Any]) -> None:
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(metadata)


def export_onnx(model, out: Path, metadata: dict[str, Any]) -> None:
    import onnx
    import torch

    pipeline = build_pipeline(model)
    height, width = torch.export.Dim("height", min=2), torch.export.Dim("width", min=2)
    with torch.no_grad():
        program = torch.onnx.export(
            pipeline,
            (example_image(model),),
            input_names=[INPUT_NAME],
            output_names=list(OUTPUT_NAMES),
            dynamic_shapes={"image": {0: height, 1: width}},
            dynamo=True,
            optimize=True,
            verbose=False,
        )
    proto = program.model_proto
    _set_metadata(proto, metadata)
    onnx.checker.check_model(proto)
    with atomic_file(out, "wb") as handle:
        handle.write(proto.SerializeToString())


def export_torchscript(model, out: Path, metadata: dict[str, Any]) -> None:
    import torch

    pipeline = build_pipeline(model)
    with torch.no_grad(), warnings.catch_warnings():
        # TorchScript is deprecated upstream but still the C++ libtorch route; the
        # tracer's note on the network's static input check is expected.
        for category in (FutureWarning, DeprecationWarning, torch.jit.TracerWarning):
            warnings.simplefilter("ignore", category)
        crop = int(model.hparams["normalisation"]["crop"])
        example = torch.zeros((1, 3, crop, crop), dtype=torch.uint8)
        # Trace the network (fixed crop), script the size-dependent pre/post-processing,
        # then freeze: constants folded, batch norm folded into the convolutions.
        pipeline.network = model.to_torchscript(method="trace", example_inputs=(example,))
        frozen = torch.jit.freeze(torch.jit.script(pipeline))
        with atomic_file(out, "wb") as handle:
            torch.jit.save(frozen, handle, _extra_files={EXTRA_FILE: json.dumps(metadata)})


def quantize_onnx(fp32: Path, out: Path, calibration: np.ndarray) -> None:
    """Static int8 (QDQ) quantisation of the convolutions of an fp32 export.

    ``calibration``: uint8 (N, H, W, 3) images (the training split) for the activation
    ranges. Only Conv nodes are quantised: the in-graph resize, the LSTMs and the
    regression layers stay fp32, so the pre/post-processing stays exact.
    """
    import tempfile

    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.images = iter(calibration)

        def get_next(self) -> dict[str, np.ndarray] | None:
            image = next(self.images, None)
            return None if image is None else {INPUT_NAME: np.ascontiguousarray(image)}

    with tempfile.TemporaryDirectory() as tmp:
        staged = Path(tmp) / "int8.onnx"
        quantize_static(
            str(fp32), str(staged), Reader(), quant_format=QuantFormat.QDQ,
            op_types_to_quantize=["Conv"], per_channel=True,
            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
        )  # fmt: skip
        proto = onnx.load(str(staged))
    metadata = json.loads(
        dict((p.key, p.value) for p in onnx.load(str(fp32)).metadata_props)[METADATA_KEY]
    )
    _set_metadata(proto, {**metadata, "quantize": "int8"})
    with atomic_file(out, "wb") as handle:
        handle.write(proto.SerializeToString())


def calibration_images(normalised: Path, model, frames: int) -> np.ndarray:
    """``frames`` evenly spaced training images of the checkpoint's normalised dataset."""
    from uwpose.evaluate import check_normalisation
    from uwpose.normalise import STATS_NAME, load_normalised

    data = load_normalised(normalised)
    norm = dict(model.hparams["normalisation"])
    check_normalisation(norm, data.stats, "checkpoint", data.root / STATS_NAME)
    images = data.split("train").images
    index = np.unique(np.linspace(0, len(images) - 1, max(1, frames)).round().astype(int))
    return np.asarray(images[index])


def export_model(
    checkpoint: Path,
    fmt: str,
    out: Path,
    quantize: str | None = None,
    calibration: Path | None = None,
    frames: int = 64,
) -> dict:
    """Write the exported model to ``out`` atomically; returns its metadata."""
    import tempfile

    from uwpose.evaluate import load_model

    if fmt not in FORMATS:
        raise ValueError(f"--format: expected one of {FORMATS}, got {fmt!r}")
    if quantize is not None and (quantize != "int8" or fmt != "onnx"):
        raise ValueError(f"--quantize {quantize}: only int8 with --format onnx is supported")
    if quantize is not None and calibration is None:
        raise ValueError("--quantize int8 needs --calibration NORMALISED_DIR (its train split)")
    model = load_model(Path(checkpoint), "cpu")
    metadata = export_metadata(model, fmt)
    if fmt == "torchscript":
        export_torchscript(model, Path(out), metadata)
    elif quantize is None:
        export_onnx(model, Path(out), metadata)
    else:
        images = calibration_images(Path(calibration), model, frames)
        with tempfile.TemporaryDirectory() as tmp:
            export_onnx(model, Path(tmp) / "fp32.onnx", metadata)
            quantize_onnx(Path(tmp) / "fp32.onnx", Path(out), images)
        metadata["quantize"] = quantize
    return metadata


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "export",
        help="export a checkpoint as a self-contained ONNX or TorchScript model",
        description="Write a model that takes one raw RGB image (uint8 H x W x 3, any size) "
        "and returns the metric pose (position float64 (3,) m, quaternion w-first w >= 0), "
        "with resize, centre crop, normalisation and de-normalisation inside. Metadata "
        "(normalisation, model, versions) is embedded. Load it with uwpose.load(FILE).",
    )
    parser.add_argument("--checkpoint", type=Path, required=True, help="a training checkpoint")
    parser.add_argument("--format", choices=FORMATS, required=True, dest="fmt")
    parser.add_argument("--out", type=Path, required=True, help="output file (written atomically)")
    parser.add_argument(
        "--quantize",
        choices=("int8",),
        help="ONNX only: static int8 quantisation of the convolutions (faster, less exact)",
    )
    parser.add_argument(
        "--calibration",
        type=Path,
        help="with --quantize: the checkpoint's normalised dataset; its train split calibrates",
    )
    parser.add_argument(
        "--calibration-frames", type=int, default=64, help="training images used (default 64)"
    )
    parser.set_defaults(func=_run)


def _run(args: Any) -> int:
    metadata = export_model(
        args.checkpoint, args.fmt, args.out, args.quantize, args.calibration,
        args.calibration_frames,
    )  # fmt: skip
    kind = args.fmt + (f", {args.quantize}" if args.quantize else "")
    print(f"exported {metadata['model']} ({kind}) -> {args.out}")
    return 0
