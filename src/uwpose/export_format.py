"""The exported model's format (a contract module): what uwpose.export writes and
uwpose.inference (``uwpose.load``, ``uwpose predict``) reads back.

docs/architecture.md, "Export contract": one uint8 RGB image in (``INPUT_NAME``), the
metric pose out (``OUTPUT_NAMES``), and JSON metadata under ``METADATA_KEY`` (ONNX
``metadata_props``; TorchScript extra file ``EXTRA_FILE``) whose ``format`` and
``format_version`` a loader checks.
"""

FORMAT_NAME = "uwpose-export"
FORMAT_VERSION = 1
METADATA_KEY = "uwpose"  # ONNX metadata_props key / TorchScript extra file stem
EXTRA_FILE = "uwpose.json"
INPUT_NAME = "image"
OUTPUT_NAMES = ("position", "quaternion")
