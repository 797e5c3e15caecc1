"""uwpose: underwater 6-DOF camera pose regression from single images."""

from typing import Any

__version__ = "0.1.0"
__all__ = ["__version__", "load"]


def __getattr__(name: str) -> Any:
    # uwpose.load lives in uwpose.inference, imported on first use: `uwpose --help`
    # and the pipeline verbs must not pay for onnxruntime or torch at import.
    if name == "load":
        from uwpose.inference import load

        return load
    raise AttributeError(f"module 'uwpose' has no attribute {name!r}")
