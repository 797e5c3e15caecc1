"""Synthetic underwater stereo recordings with exact poses (the built-in data source).

``generate(scenario, out, ...)`` renders a scenario of ``conf/scenarios`` into a raw
recording directory (docs/architecture.md, "Raw recordings"). The parts:
``settings`` (configs and validation), ``scene`` and ``textures`` (scenes in data),
``camera`` (intrinsics, rig), ``trajectory`` (passes), ``water`` and ``render``
(image formation), ``writers`` (ROS 2 MCAP bags, EuRoC folders), ``plots``.
"""

from uwpose.synth.pipeline import GenerateSummary, generate
from uwpose.synth.settings import available

__all__ = ["GenerateSummary", "available", "generate"]
