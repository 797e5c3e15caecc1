"""An export as an MLflow model (a contract module): the pyfunc that the MLflow model
registry, ``mlflow.pyfunc.load_model`` and ``mlflow models serve`` use.

``uwpose export --mlflow`` logs it into the training run (``log_pose_model``). The model
holds the export file (ONNX or TorchScript) as its one artifact and uwpose's own code
(``code_paths``), so loading it needs no uwpose install, only the runtime packages.

Request and answer (``mlflow models serve``, POST /invocations)::

    {"dataframe_split": {"columns": ["image"], "data": [["<base64 PNG or JPEG>"]]}}
    -> {"predictions": [{"px": ..., "py": ..., "pz": ..., "qw": ..., "qx": ..., ...}]}

One row per image: an encoded image file (any size, decoded as training decodes images);
the answer is the metric pose T_wc, position in metres, w-first unit quaternion, w >= 0.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import mlflow.pyfunc
import numpy as np

ARTIFACT = "export"  # the artifact key of the export file
MODEL_NAME = "model"  # where the model goes in the run's artifacts: runs:/<run>/model
INPUT_COLUMN = "image"
POSE_COLUMNS = ("px", "py", "pz", "qw", "qx", "qy", "qz")
# What loading the model needs besides uwpose's code (shipped in the model): the
# runtime of an ONNX export. A TorchScript export needs torch as well.
RUNTIME_REQUIREMENTS = ("numpy", "pandas", "opencv-python-headless", "onnxruntime", "scipy")


def poses_frame(predictor: Any, images: Any) -> Any:
    """A DataFrame of POSE_COLUMNS, one row per encoded image of ``images``."""
    import pandas as pd

    from uwpose.inference import decode_image

    decoded = [
        decode_image(np.frombuffer(bytes(data), dtype=np.uint8), f"{INPUT_COLUMN} row {i}")
        for i, data in enumerate(images)
    ]
    poses = predictor.predict_batch(decoded)
    return pd.DataFrame([p.as_vector() for p in poses], columns=list(POSE_COLUMNS))


class PoseModel(mlflow.pyfunc.PythonModel):
    """uwpose.load over the export artifact; ``predict`` takes a DataFrame whose ``image``
    column holds encoded image bytes."""

    def load_context(self, context: Any) -> None:
        from uwpose.inference import load

        self.predictor = load(context.artifacts[ARTIFACT])

    def predict(self, context: Any, model_input: Any, params: Any = None) -> Any:
        return poses_frame(self.predictor, model_input[INPUT_COLUMN])


def example_request(image: np.ndarray) -> Any:
    """A one-row input DataFrame: ``image`` (uint8 RGB) encoded as PNG."""
    import pandas as pd

    ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("OpenCV could not encode the example image as PNG")
    return pd.DataFrame({INPUT_COLUMN: [png.tobytes()]})


def log_pose_model(export: Path, run_id: str, example_image: np.ndarray) -> str:
    """Log ``export`` as an MLflow pyfunc model into run ``run_id`` of the current
    tracking URI, with a signature and an input example; returns the model URI."""
    from mlflow.models import infer_signature

    import uwpose
    from uwpose.inference import load

    example = example_request(example_image)
    signature = infer_signature(example, poses_frame(load(export), example[INPUT_COLUMN]))
    with mlflow.start_run(run_id=run_id):
        info = mlflow.pyfunc.log_model(
            name=MODEL_NAME,
            python_model=PoseModel(),
            artifacts={ARTIFACT: str(export)},
            signature=signature,
            input_example=example,
            code_paths=[str(Path(uwpose.__file__).parent)],
            pip_requirements=list(RUNTIME_REQUIREMENTS),
        )
    return info.model_uri
