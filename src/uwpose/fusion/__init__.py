"""Fusion of the pose regressor with the vehicle's own sensors (IMU, depth, DVL).

A library on numpy and scipy alone (a runtime module: it runs on the vehicle install):
an error-state EKF over position, velocity, orientation and the IMU biases
(``uwpose.fusion.ekf``), the causal pass over a recording's streams with an optional
RTS smoother (``filter``, ``smoother``), the same pass fed reading by reading on
the vehicle (``online``), the input arrays and their checks
(``streams``) and the settings of conf/fuse/default.yaml (``settings``). docs/fusion.md has the
models, the conventions and the measured figures.
"""

from __future__ import annotations

from uwpose.fusion.ekf import ErrorStateEkf, Noise, NominalState, UpdateOutcome
from uwpose.fusion.filter import (
    FusionResult,
    InitialState,
    StreamCounts,
    Trajectory,
    fuse,
    gate_threshold,
)
from uwpose.fusion.online import FusedFrame, OnlineFusion
from uwpose.fusion.settings import FusionSettings, load
from uwpose.fusion.streams import DepthStream, DvlStream, Extrinsics, ImuStream, PoseStream

__all__ = [
    "DepthStream",
    "DvlStream",
    "ErrorStateEkf",
    "Extrinsics",
    "FusedFrame",
    "FusionResult",
    "FusionSettings",
    "ImuStream",
    "InitialState",
    "NominalState",
    "OnlineFusion",
    "Noise",
    "PoseStream",
    "StreamCounts",
    "Trajectory",
    "UpdateOutcome",
    "fuse",
    "gate_threshold",
    "load",
]
