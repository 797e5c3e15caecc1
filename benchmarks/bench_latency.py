"""Batch-1 latency of the four presets: eager fp32, eager bf16, TorchScript, ONNX Runtime.

    nice -n 19 .venv/bin/python benchmarks/bench_latency.py [--resolution 224] [--int8]

Random-initialised weights (latency does not depend on them). Eager paths time
``predict_metric`` on a uint8 (1, 3, R, R) crop; exported paths time the whole export
graph on a raw uint8 S x S RGB image (S = R * 256 / 224: the resize, crop,
normalisation and de-normalisation included). Printed beside the bare torchvision
ResNet-50 at the same resolution, eager fp32 and bf16, measured in the same run
(measured earlier on the 2-core Intel Xeon with AMX: 37 ms fp32, 23 ms bf16 p50 at 224).
``--int8`` adds ONNX Runtime with static int8 quantisation (uwpose export --quantize int8,
conf/export/int8.yaml; calibrated here on random images, which sets the speed, not the
accuracy). ``--profile`` prints, per ONNX Runtime path, where its time goes: the share
of each op type in the summed kernel times of onnxruntime's profiler (shares hold on a
loaded machine where absolute times do not). ``--openvino`` times the same ONNX files (fp32,
and the int8 QDQ one with ``--int8``) in OpenVINO's CPU runtime as well, where the
``openvino`` package is installed (it is no dependency of uwpose: on the 2-core AMD EPYC
Zen 3 it ran at ONNX Runtime's speed; its int8 kernels for AMX and VNNI are the reason
to measure it on the other processors).
"""

from __future__ import annotations

import argparse
import collections
import importlib.util
import json
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import yaml

from uwpose.config import app_config_dir
from uwpose.machine import describe

PRESETS = ("posenet_googlenet", "posenet_resnet50", "poselstm_resnet50", "poselstm_googlenet")


def percentiles(times: list[float]) -> tuple[float, float]:
    return float(np.percentile(times, 50)), float(np.percentile(times, 95))


def interleaved(paths: dict[str, Callable[[], object]], n: int, rounds: int) -> dict:
    """ms per call of every path, timed in turns: a shared machine's load hits all alike."""
    times: dict[str, list[float]] = {name: [] for name in paths}
    for _ in range(rounds):
        for name, fn in paths.items():
            fn()  # warm-up after the others ran (caches, thread pools)
            for _ in range(max(1, n // rounds)):
                start = time.perf_counter()
                fn()
                times[name].append(1000.0 * (time.perf_counter() - start))
    return {name: percentiles(t) for name, t in times.items()}


def build_model(preset: str, resolution: int):
    """The network `uwpose export` exports (a PoseNetwork, as checkpoint.load_model
    returns; a LightningModule outside a Trainer cannot be traced), random weights."""
    from uwpose.models.network import PoseNetwork

    config = yaml.safe_load((app_config_dir("train") / "model" / f"{preset}.yaml").read_text())
    normalisation = {
        "position_min": [-0.2, -0.3, 0.3], "position_max": [0.2, 0.3, 0.5],
        "image_mean": [0.3, 0.4, 0.5], "image_std": [0.2, 0.2, 0.25], "crop": resolution,
        "image_size": round(resolution * 256 / 224), "dataset": "bench",
        "source_fingerprint": "bench",
    }  # fmt: skip
    torch.manual_seed(0)
    return PoseNetwork({"model": config, "normalisation": normalisation}).eval()


def reference(resolution: int) -> dict[tuple[str, str], Callable[[], object]]:
    import torchvision

    net = torchvision.models.resnet50().eval().to(memory_format=torch.channels_last)
    x = torch.randn(1, 3, resolution, resolution).contiguous(memory_format=torch.channels_last)

    def bf16() -> object:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return net(x)

    return {("reference", "resnet50 eager fp32"): lambda: net(x),
            ("reference", "resnet50 eager bf16"): bf16}  # fmt: skip


def ort_session(path: Path, threads: int, profile: bool = False):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if profile:
        options.enable_profiling = True
        options.profile_file_prefix = str(path.with_suffix(""))
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def op_shares(path: Path, feed: dict, threads: int, runs: int) -> list[tuple[str, float]]:
    """(op type, share of the summed kernel time) of ``runs`` profiled runs, largest first."""
    session = ort_session(path, threads, profile=True)
    for _ in range(runs):
        session.run(None, feed)
    with open(session.end_profiling()) as handle:
        events = json.load(handle)
    totals: collections.Counter[str] = collections.Counter()
    for event in events:
        if event.get("cat") == "Node" and event["name"].endswith("_kernel_time"):
            totals[event["args"]["op_name"]] += event["dur"]
    total = sum(totals.values())
    return [(op, dur / total) for op, dur in totals.most_common()]


def openvino_call(path: Path, threads: int, feed: dict) -> Callable[[], object]:
    """A batch-1 call of ``path`` (ONNX) compiled by OpenVINO for the CPU, latency-tuned."""
    import openvino

    core = openvino.Core()
    # f32: on an AVX-512-BF16 or AMX CPU OpenVINO otherwise runs the fp32 nodes in bf16 (its
    # CPU default), 12 mm off the checkpoint's positions (Zen 5): not the exported model.
    settings = {
        "INFERENCE_NUM_THREADS": threads,
        "PERFORMANCE_HINT": "LATENCY",
        "INFERENCE_PRECISION_HINT": "f32",
    }
    request = core.compile_model(core.read_model(str(path)), "CPU", settings).create_infer_request()
    return lambda: request.infer(feed)


def preset_paths(preset: str, args: argparse.Namespace, work: Path) -> dict:
    """(preset, path) -> a batch-1 call, for every path of one preset."""
    from uwpose.export import example_image, export_metadata, export_onnx, export_torchscript

    model = build_model(preset, args.resolution)
    crop = torch.randint(0, 256, (1, 3, args.resolution, args.resolution), dtype=torch.uint8)
    image = example_image(model)

    def bf16() -> object:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return model.predict_metric(crop)

    paths = {"eager fp32": lambda: model.predict_metric(crop), "eager bf16": bf16}
    ts_path, onnx_path = work / f"{preset}.pt", work / f"{preset}.onnx"
    export_torchscript(model, ts_path, export_metadata(model, "torchscript"))
    scripted = torch.jit.load(str(ts_path))
    paths["torchscript"] = lambda: scripted(image)
    export_onnx(model, onnx_path, export_metadata(model, "onnx"))
    feed = {"image": image.numpy()}
    fp32 = ort_session(onnx_path, args.threads)
    paths["onnxruntime"] = lambda: fp32.run(None, feed)
    onnx_files = {"onnxruntime": onnx_path}
    if args.int8:
        from uwpose.export import int8_settings, quantize_onnx

        int8_path = work / f"{preset}.int8.onnx"
        rng = np.random.default_rng(0)
        calibration = rng.integers(0, 256, (8, *image.shape), np.uint8)
        quantize_onnx(onnx_path, int8_path, calibration, int8_settings(args.set))
        int8 = ort_session(int8_path, args.threads)
        paths["onnxruntime int8"] = lambda: int8.run(None, feed)
        onnx_files["onnxruntime int8"] = int8_path
    if args.openvino:
        for name, path in list(onnx_files.items()):
            paths[name.replace("onnxruntime", "openvino")] = openvino_call(path, args.threads, feed)
    if args.profile:
        for name, path in onnx_files.items():
            shares = op_shares(path, feed, args.threads, args.n)
            top = ", ".join(f"{op} {100 * share:.1f}%" for op, share in shares[:8])
            print(f"profile {preset} {name}: {top}")
    return {(preset, name): fn for name, fn in paths.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=224, help="crop side R (demo: 56)")
    parser.add_argument("--presets", nargs="+", default=list(PRESETS))
    parser.add_argument("-n", type=int, default=50, help="timed runs per path")
    parser.add_argument("--rounds", type=int, default=5, help="turns the paths are timed in")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--int8", action="store_true", help="also ONNX Runtime int8 (static)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="with --int8: override a key of conf/export/int8.yaml (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--openvino", action="store_true", help="also OpenVINO on the same ONNX files"
    )
    parser.add_argument(
        "--profile", action="store_true", help="op-type shares of each ONNX Runtime path"
    )
    args = parser.parse_args()
    if args.openvino and importlib.util.find_spec("openvino") is None:
        # Before minutes of exports and quantisation, not after them.
        parser.error("--openvino: the openvino package is not installed "
                     "(.venv/bin/pip install openvino)")  # fmt: skip
    torch.set_num_threads(args.threads)
    size = round(args.resolution * 256 / 224)
    print(describe())
    print(f"batch 1, crop {args.resolution} px (exported paths: raw {size}x{size} input), "
          f"{args.threads} threads, torch {torch.__version__}, "
          f"load average {os.getloadavg()[0]:.2f} at the start")  # fmt: skip
    paths = reference(args.resolution)
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            paths.update(preset_paths(preset, args, Path(tmp)))
        with torch.inference_mode():
            results = interleaved(paths, args.n, args.rounds)
    base = results[("reference", "resnet50 eager fp32")][0]
    print(f"{'model':<20} {'path':<20} {'p50 ms':>8} {'p95 ms':>8} {'p50/ref fp32':>13}")
    for (model, path), (p50, p95) in results.items():
        print(f"{model:<20} {path:<20} {p50:8.2f} {p95:8.2f} {p50 / base:13.2f}")
    print(f"load average {os.getloadavg()[0]:.2f} at the end (this run itself adds about 2)")


if __name__ == "__main__":
    main()
