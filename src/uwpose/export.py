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
computed, and only when the image is not already S x S: INTER_AREA at scale 1 is the
identity, so an S x S image (what uwpose.load's predictors pass, resized by cv2) takes
a branch (an ONNX If) that only crops. ``--quantize int8`` is set in
conf/export/int8.yaml (``quantize_onnx``). The metadata (normalisation, model, uwpose
and format version) is stored in ONNX ``metadata_props`` and in the TorchScript extra
file ``uwpose.json``.
"""

from __future__ import annotations

import ast
import json
import logging
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uwpose import __version__
from uwpose.atomic import atomic_file, check_output_target
from uwpose.checkpoint import CROP, IMAGE_SIZE, check_normalisation, load_model
from uwpose.config import config_dir, settings_with_overrides
from uwpose.errors import ConfigError
from uwpose.export_format import (
    EXTRA_FILE,
    FORMAT_NAME,
    FORMAT_VERSION,
    INPUT_NAME,
    METADATA_KEY,
    OUTPUT_NAMES,
)
from uwpose.normalised import STATS_NAME, load_normalised

logger = logging.getLogger(__name__)

FORMATS = ("onnx", "torchscript")
NAME_SCOPES = "pkg.torch.onnx.name_scopes"  # node metadata torch.onnx writes: module paths
INT8_CHOICES = {  # conf/export/int8.yaml keys with a fixed set of values
    "lstm": ("dynamic", "fp32"),
    "activation_type": ("QUInt8", "QInt8"),  # onnxruntime.quantization.QuantType names
    "weight_type": ("QInt8", "QUInt8"),
}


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

    from uwpose.models.positions import denormalise_positions, position_scaling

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
            self.size = int(normalisation[IMAGE_SIZE])
            self.crop = int(normalisation[CROP])
            self.offset = (self.size - self.crop) // 2
            # float64 minimum and scale, as PositionScaler computes them (uwpose.normalised).
            position_min, position_scale = position_scaling(normalisation)
            self.register_buffer("position_min", position_min)
            self.register_buffer("position_scale", position_scale)

        def crop_image(self, image: torch.Tensor) -> torch.Tensor:
            """uint8 (H, W, 3) -> the uint8 (1, 3, crop, crop) network input."""
            if torch.jit.is_scripting():
                if image.shape[0] == self.size and image.shape[1] == self.size:
                    return self.centre(image)
                return self.resize(image)
            return self.exported_crop(image)

        @torch.jit.unused
        def exported_crop(self, image: torch.Tensor) -> torch.Tensor:
            """torch.cond -> an ONNX If: an S x S image only needs the centre crop, and the
            resize (some 40 small nodes and two fp32 matrix products) runs otherwise."""
            square = (image.shape[0] == self.size) & (image.shape[1] == self.size)
            return torch.cond(square, self.centre, self.resize, (image,))

        def centre(self, image: torch.Tensor) -> torch.Tensor:
            """uint8 (S, S, 3) -> (1, 3, crop, crop): the crop alone (INTER_AREA at scale 1)."""
            end = self.offset + self.crop
            crop = image[self.offset : end, self.offset : end].permute(2, 0, 1)
            # A torch.cond branch returns a fresh tensor of the other branch's shape and strides.
            return crop.contiguous().view(1, 3, self.crop, self.crop)

        def resize(self, image: torch.Tensor) -> torch.Tensor:
            """uint8 (H, W, 3) -> (1, 3, crop, crop) through INTER_AREA to S x S."""
            height, width = image.shape[0], image.shape[1]
            rows = area_weights(height, self.size, self.offset, self.crop)
            cols = area_weights(width, self.size, self.offset, self.crop)
            planes = image.permute(2, 0, 1).to(torch.float32)  # (3, H, W)
            resized = torch.matmul(torch.matmul(rows, planes), cols.t())
            return torch.clamp(torch.round(resized), 0.0, 255.0).to(torch.uint8).unsqueeze(0)

        def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            position, quaternion = self.network(self.crop_image(image))
            # The model's own de-normalisation (= PositionScaler.inverse), in float64.
            metric = denormalise_positions(position[0], self.position_min, self.position_scale)
            q = quaternion[0]
            q = torch.where(q[0] < 0.0, -q, q)
            return metric, q

    return ExportPipeline


def build_pipeline(model):
    """The exportable module around an eval-mode network (checkpoint.load_model's
    PoseNetwork: a LightningModule outside a Trainer cannot be traced)."""
    return _pipeline_class()(model.eval(), dict(model.hparams["normalisation"])).eval()


def example_image(model):
    """A raw uint8 image of the normalised size, as the graph would see from a camera."""
    import torch

    size = int(model.hparams["normalisation"][IMAGE_SIZE])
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
        crop = int(model.hparams["normalisation"][CROP])
        example = torch.zeros((1, 3, crop, crop), dtype=torch.uint8)
        # Trace the network (fixed crop), script the size-dependent pre/post-processing,
        # then freeze: constants folded, batch norm folded into the convolutions.
        pipeline.network = torch.jit.trace(model.eval(), example_inputs=(example,))
        frozen = torch.jit.freeze(torch.jit.script(pipeline))
        with atomic_file(out, "wb") as handle:
            torch.jit.save(frozen, handle, _extra_files={EXTRA_FILE: json.dumps(metadata)})


def int8_settings(overrides: Sequence[str] = ()) -> dict[str, Any]:
    """conf/export/int8.yaml with ``KEY=VALUE`` overrides; a misspelt key is an error."""
    path = config_dir() / "export" / "int8.yaml"
    settings = settings_with_overrides(path, overrides, "int8")
    for key, choices in INT8_CHOICES.items():
        if settings[key] not in choices:
            raise ConfigError(
                f"{path}, field {key!r}: expected one of {choices}, got {settings[key]!r}"
            )
    return settings


def scoped_nodes(proto, scopes: Sequence[str]) -> list[str]:
    """Names of the nodes that torch exported from inside any of the module ``scopes``."""
    names = []
    for node in proto.graph.node:
        meta = {p.key: p.value for p in node.metadata_props}
        if set(ast.literal_eval(meta.get(NAME_SCOPES, "[]"))) & set(scopes):
            names.append(node.name)
    return names


def quantize_onnx(
    fp32: Path, out: Path, calibration: np.ndarray, settings: dict[str, Any] | None = None
) -> None:
    """Static int8 (QDQ) quantisation of an fp32 export, as conf/export/int8.yaml says.

    ``calibration``: uint8 (N, H, W, 3) images (the training split) for the activation
    ranges. The graph is constant-folded first (``quant_pre_process``: the LSTM weights
    become initialisers), then the nodes of ``settings["scopes"]`` are quantised
    statically and the LSTMs dynamically; the pre/post-processing stays fp32 and exact.
    """
    import tempfile

    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_dynamic,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    settings = settings or int8_settings()

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.images = iter(calibration)

        def get_next(self) -> dict[str, np.ndarray] | None:
            image = next(self.images, None)
            return None if image is None else {INPUT_NAME: np.ascontiguousarray(image)}

    source = onnx.load(str(fp32))
    nodes = scoped_nodes(source, settings["scopes"])
    with tempfile.TemporaryDirectory() as tmp:
        folded, static = Path(tmp) / "folded.onnx", Path(tmp) / "static.onnx"
        # Symbolic shape inference cannot follow the dynamic H x W of the resize.
        quant_pre_process(str(fp32), str(folded), skip_symbolic_shape=True)
        quantize_static(
            str(folded), str(static), Reader(), quant_format=QuantFormat.QDQ,
            nodes_to_quantize=nodes, per_channel=settings["per_channel"],
            reduce_range=settings["reduce_range"],
            activation_type=QuantType[settings["activation_type"]],
            weight_type=QuantType[settings["weight_type"]],
        )  # fmt: skip
        staged = static
        if settings["lstm"] == "dynamic" and any(n.op_type == "LSTM" for n in source.graph.node):
            staged = Path(tmp) / "lstm.onnx"
            quantize_dynamic(
                str(static), str(staged), op_types_to_quantize=["LSTM"],
                per_channel=settings["per_channel"], reduce_range=settings["reduce_range"],
                weight_type=QuantType.QInt8,
            )  # fmt: skip
        proto = onnx.load(str(staged))
    metadata = json.loads(dict((p.key, p.value) for p in source.metadata_props)[METADATA_KEY])
    _set_metadata(proto, {**metadata, "quantize": "int8", "quantize_settings": settings})
    with atomic_file(out, "wb") as handle:
        handle.write(proto.SerializeToString())


def calibration_images(normalised: Path, model, frames: int) -> np.ndarray:
    """``frames`` evenly spaced training images of the checkpoint's normalised dataset."""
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
    frames: int | None = None,
    overrides: Sequence[str] = (),
) -> dict:
    """Write the exported model to ``out`` atomically; returns its metadata.

    ``frames`` (default: conf/export/int8.yaml) and ``overrides`` (``KEY=VALUE`` for that
    file) apply with ``quantize="int8"`` only.
    """
    import tempfile

    if fmt not in FORMATS:
        raise ConfigError(f"--format: expected one of {FORMATS}, got {fmt!r}")
    if quantize is not None and (quantize != "int8" or fmt != "onnx"):
        raise ConfigError(f"--quantize {quantize}: only int8 with --format onnx is supported")
    if quantize is not None and calibration is None:
        raise ConfigError("--quantize int8 needs --calibration NORMALISED_DIR (its train split)")
    if quantize is None and overrides:
        raise ConfigError("--set: int8 settings need --quantize int8")
    settings = int8_settings(overrides) if quantize is not None else None
    check_output_target(out, "--out", directory=False)
    model = load_model(Path(checkpoint), "cpu")
    metadata = export_metadata(model, fmt)
    if fmt == "torchscript":
        export_torchscript(model, Path(out), metadata)
    elif settings is None:
        export_onnx(model, Path(out), metadata)
    else:
        count = settings["calibration_frames"] if frames is None else frames
        images = calibration_images(Path(calibration), model, count)
        with tempfile.TemporaryDirectory() as tmp:
            export_onnx(model, Path(tmp) / "fp32.onnx", metadata)
            quantize_onnx(Path(tmp) / "fp32.onnx", Path(out), images, settings)
        metadata.update(quantize=quantize, quantize_settings=settings)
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
        help="ONNX only: static int8 quantisation (conf/export/int8.yaml; faster, less exact)",
    )
    parser.add_argument(
        "--calibration",
        type=Path,
        help="with --quantize: the checkpoint's normalised dataset; its train split calibrates",
    )
    parser.add_argument(
        "--calibration-frames",
        type=int,
        help="training images used (default: calibration_frames of conf/export/int8.yaml)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="overrides",
        help="with --quantize: override a key of conf/export/int8.yaml (repeatable)",
    )
    parser.add_argument(
        "--mlflow",
        action="store_true",
        help="also log the export as an MLflow model (a pyfunc, with signature and input "
        "example) into the checkpoint's training run: the run id and tracking URI of the "
        "train_summary.json beside it (MLFLOW_TRACKING_URI wins); serve it with "
        "`mlflow models serve -m URI --env-manager local`",
    )
    parser.set_defaults(func=_run)


def training_run(checkpoint: Path) -> tuple[str, str]:
    """(tracking URI, run id) of the run that trained ``checkpoint``."""
    from uwpose.atomic import read_json
    from uwpose.rundir import SUMMARY_NAME

    path = Path(checkpoint).parent / SUMMARY_NAME
    if not path.is_file():
        raise ConfigError(f"--mlflow: {path} not found; it names the checkpoint's MLflow run")
    summary = read_json(path)
    run_id, uri = summary.get("mlflow_run_id"), summary.get("tracking_uri")
    uri = os.environ.get("MLFLOW_TRACKING_URI") or uri
    if not run_id or not uri:
        raise ConfigError(
            f"--mlflow: {path}, fields 'mlflow_run_id' / 'tracking_uri': {run_id!r} / {uri!r};"
            " the checkpoint was trained without MLflow (logger=none)"
        )
    return uri, run_id


def log_export_to_mlflow(checkpoint: Path, export: Path) -> str:
    """Log ``export`` as an MLflow model into the checkpoint's training run; its URI."""
    import mlflow

    from uwpose.mlflow_model import log_pose_model

    uri, run_id = training_run(checkpoint)
    mlflow.set_tracking_uri(uri)
    image = example_image(load_model(Path(checkpoint), "cpu")).numpy()
    return log_pose_model(export, run_id, image)


def _run(args: Any) -> int:
    if args.mlflow:
        training_run(args.checkpoint)  # before any work: the run must be known
    metadata = export_model(
        args.checkpoint, args.fmt, args.out, args.quantize, args.calibration,
        args.calibration_frames, args.overrides,
    )  # fmt: skip
    kind = args.fmt + (f", {args.quantize}" if args.quantize else "")
    logger.info(f"exported {metadata['model']} ({kind}) -> {args.out}")
    if args.mlflow:
        logger.info(f"logged as an MLflow model: {log_export_to_mlflow(args.checkpoint, args.out)}")
    return 0
