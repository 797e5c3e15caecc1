"""Reading ROS bags (a contract module): ROS 1 ``.bag``, ROS 2 sqlite3 and MCAP, with
rosbags (no ROS install).

The ingest format (uwpose.ingest.formats.rosbag) and ``uwpose predict`` both read bags
through these functions: open a bag, iterate its messages (damage becomes a
RecordingError naming the bag), a message's header stamp, and a ``sensor_msgs/Image``'s
pixels. Stamps are header stamps, never the bag's receive time.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.errors import RecordingError

BAG_FILES = (".bag", ".mcap", ".db3")
IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")


@contextlib.contextmanager
def open_bag(path: Path) -> Iterator[Any]:
    """An open rosbags AnyReader of the bag at ``path``; a damaged bag is a RecordingError."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE
    try:
        reader = AnyReader([path], default_typestore=get_typestore(store))
        reader.open()
    except Exception as exc:  # rosbags raises several types for damaged files
        raise RecordingError(
            f"{path}: cannot open the bag; it may be truncated or corrupt "
            f"({type(exc).__name__}: {exc})"
        ) from None
    try:
        yield reader
    finally:
        reader.close()


def messages(reader: Any, connections: list, path: Path) -> Iterator[tuple[Any, Any]]:
    """(connection, deserialised message) in log order; damage becomes a RecordingError."""
    stream = reader.messages(connections=connections)
    while True:
        try:
            conn, _, raw = next(stream)
            msg = reader.deserialize(raw, conn.msgtype)
        except StopIteration:
            return
        except Exception as exc:
            raise RecordingError(
                f"{path}: cannot read the bag's messages; it may be truncated or corrupt "
                f"({type(exc).__name__}: {exc})"
            ) from None
        yield conn, msg


def header_stamp(msg: Any) -> int:
    """A message's header stamp in integer nanoseconds."""
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


ENCODINGS = {  # ROS encoding -> (channels, dtype, cv2 colour conversion to BGR or None)
    "bgr8": (3, np.uint8, None),
    "rgb8": (3, np.uint8, "rgb"),
    "bgra8": (4, np.uint8, None),
    "rgba8": (4, np.uint8, "rgba"),
    "mono8": (1, np.uint8, None),
    "8UC1": (1, np.uint8, None),
    "mono16": (1, np.uint16, None),
    "16UC1": (1, np.uint16, None),
}


def pixels_from_image(msg: Any, where: str) -> np.ndarray:
    """sensor_msgs/Image -> an array cv2 can write (BGR, BGRA, grey, 16-bit grey)."""
    if msg.encoding not in ENCODINGS:
        raise RecordingError(
            f"{where}: unsupported image encoding {msg.encoding!r}; "
            f"expected one of {list(ENCODINGS)}"
        )
    channels, dtype, convert = ENCODINGS[msg.encoding]
    itemsize = np.dtype(dtype).itemsize
    row = msg.width * channels * itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if msg.step < row or data.size < msg.step * msg.height:
        raise RecordingError(
            f"{where}: image data is {data.size} bytes, expected {msg.step * msg.height}"
        )
    rows = data[: msg.step * msg.height].reshape(msg.height, msg.step)[:, :row]
    order = ">" if msg.is_bigendian else "<"
    pixels = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(order))
    pixels = pixels.reshape(msg.height, msg.width, channels).astype(dtype, copy=False)
    if convert == "rgb":
        pixels = pixels[..., ::-1]
    elif convert == "rgba":
        pixels = pixels[..., [2, 1, 0, 3]]
    return np.ascontiguousarray(pixels.squeeze(-1) if channels == 1 else pixels)
