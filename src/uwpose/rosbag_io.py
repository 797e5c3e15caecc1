"""Reading ROS bags (a contract module): ROS 1 ``.bag``, ROS 2 sqlite3 and MCAP, with
rosbags (no ROS install).

The ingest format (uwpose.ingest.formats.rosbag) and ``uwpose predict`` both read bags
through these functions: open a bag, iterate its messages (damage becomes a
RecordingError naming the bag), a message's header stamp, and an image message's pixels
(every ``sensor_msgs/Image`` encoding ROS cameras publish, through rosbags-image, as
8-bit BGR or grey). Stamps are header stamps, never the bag's receive time. Writing
poses as a bag is uwpose.pose_bag.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.errors import ImageError, RecordingError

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


def sensor_row(kind: str, msgtype: str, msg: Any) -> tuple[float, ...]:
    """A vehicle sensor message's values: ``imu`` (sensor_msgs/Imu) angular velocity then
    linear acceleration; ``depth`` (FluidPressure) the pressure in Pa; ``dvl``
    (TwistStamped or TwistWithCovarianceStamped) the linear velocity."""
    if kind == "imu":
        w, a = msg.angular_velocity, msg.linear_acceleration
        return (w.x, w.y, w.z, a.x, a.y, a.z)
    if kind == "depth":
        return (msg.fluid_pressure,)
    twist = msg.twist.twist if "WithCovariance" in msgtype else msg.twist
    return (twist.linear.x, twist.linear.y, twist.linear.z)


# --- image pixels --------------------------------------------------------------------------
# rosbags-image (rosbags.image, cv_bridge's conversions without ROS) converts every encoding
# ROS cameras publish; uwpose checks the message's sizes first and makes the result 8-bit.

NAMED_ENCODINGS = (  # colour, Bayer and YUV encodings converted to BGR; mono kept grey
    "rgb8", "bgr8", "rgba8", "bgra8", "mono8",
    "rgb16", "bgr16", "rgba16", "bgra16", "mono16",
    "bayer_rggb8", "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8",
    "bayer_rggb16", "bayer_bggr16", "bayer_gbrg16", "bayer_grbg16",
    "yuv422", "uyvy", "yuv422_yuy2", "yuyv", "nv12", "nv21",
)  # fmt: skip
GENERIC_ENCODINGS = ("8UC1", "8UC3", "8UC4", "16UC1", "16UC3", "16UC4")  # grey, BGR, BGRA
YUV420 = ("nv12", "nv21")  # a Y plane of height rows, then a UV plane of height / 2 rows


def _unsupported(encoding: str, where: str) -> RecordingError:
    return RecordingError(
        f"{where}: encoding: unsupported image encoding {encoding!r}; expected one of "
        f"{', '.join(NAMED_ENCODINGS + GENERIC_ENCODINGS)}"
    )


def to_uint8(pixels: np.ndarray) -> np.ndarray:
    """16-bit pixels keep their high byte (value >> 8), as OpenCV reads a 16-bit PNG into
    8 bits (IMREAD_COLOR, what normalise does): the one 16-to-8-bit rule of uwpose."""
    if pixels.dtype == np.uint16:
        return (pixels >> 8).astype(np.uint8)
    return pixels


def _compact(msg: Any, encoding: str, where: str) -> tuple[Any, bool, int]:
    """The message with its row padding dropped and its sizes checked (rosbags-image reads
    rows as contiguous), whether its pixels are grey (kept as one channel), its bit depth."""
    from types import SimpleNamespace

    from rosbags.image.image import Format, ImageFormatError, to_cvtype

    try:
        depth, fmt, typestr, channels = to_cvtype(encoding)
    except ImageFormatError:
        raise _unsupported(encoding, where) from None
    if fmt == Format.GENERIC and encoding not in GENERIC_ENCODINGS:
        raise _unsupported(encoding, where)  # signed, float (depth) or 2-channel data
    pixel = np.dtype(typestr).itemsize * channels
    row = msg.width * pixel
    rows = msg.height * 3 // 2 if encoding in YUV420 else msg.height
    if msg.width < 1 or msg.height < 1:
        raise RecordingError(f"{where}: width, height: image is {msg.width} x {msg.height}")
    if msg.step < row:
        raise RecordingError(
            f"{where}: step: {msg.step} bytes per row, expected at least {row} (width "
            f"{msg.width} x {pixel} bytes per pixel of {encoding})"
        )
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if data.size < msg.step * rows:
        raise RecordingError(
            f"{where}: data: {data.size} bytes, expected {msg.step * rows} (step {msg.step} "
            f"x {rows} rows)"
        )
    pixels = np.ascontiguousarray(data[: msg.step * rows].reshape(rows, msg.step)[:, :row])
    # rosbags-image reads a YUV 4:2:0 image's two planes when height counts their rows.
    compact = SimpleNamespace(
        height=rows, width=msg.width, encoding=encoding, is_bigendian=msg.is_bigendian,
        data=pixels.reshape(-1), step=row,
    )  # fmt: skip
    grey = channels == 1 and fmt in (Format.GRAY, Format.GENERIC)
    return compact, grey, depth


def _convert(convert: Any, where: str, encoding: str, *args: Any) -> np.ndarray:
    import cv2
    from rosbags.image import ImageError as ConversionError

    try:
        return convert(*args)
    except (ConversionError, cv2.error, ValueError, TypeError) as exc:
        raise RecordingError(f"{where}: cannot convert the {encoding} image ({exc})") from None


def pixels_from_image(msg: Any, where: str) -> np.ndarray:
    """A sensor_msgs/Image (any encoding in NAMED_ENCODINGS or GENERIC_ENCODINGS), or a
    CompressedImage of a Bayer mosaic, as uint8 BGR (H, W, 3) or, for mono images, grey
    (H, W): Bayer demosaiced and YUV converted by rosbags-image (OpenCV's conversions),
    alpha dropped, 16-bit to 8-bit by ``to_uint8``."""
    from rosbags.image import image_to_cvimage, message_to_cvimage
    from rosbags.image.image import convert_color

    if is_compressed(msg):
        encoding = compressed_encoding(msg)
        mosaic = _decode(msg, where, unchanged=True)
        if mosaic.ndim != 2:
            raise RecordingError(f"{where}: format {msg.format!r} but a colour image inside")
        target = "bgr16" if mosaic.dtype == np.uint16 else "bgr8"
        return to_uint8(_convert(convert_color, where, encoding, mosaic, encoding, target))
    compact, grey, depth = _compact(msg, msg.encoding, where)
    if grey or msg.encoding in GENERIC_ENCODINGS:  # no conversion: grey, BGR or BGRA
        pixels = _convert(image_to_cvimage, where, msg.encoding, compact)
        pixels = pixels if pixels.ndim == 2 else pixels[..., :3]
    else:
        target = "bgr16" if depth == 16 else "bgr8"
        pixels = _convert(message_to_cvimage, where, msg.encoding, compact, target)
    return np.ascontiguousarray(to_uint8(pixels))


def is_compressed(msg: Any) -> bool:
    """A sensor_msgs/CompressedImage (it has ``format``), not an Image."""
    return hasattr(msg, "format")


def compressed_encoding(msg: Any) -> str:
    """The encoding a CompressedImage's ``format`` names first (image_transport writes
    ``"bayer_rggb8; png compressed bayer_rggb8"``, ``"bgr8; jpeg compressed bgr8"``, or
    just ``"jpeg"``)."""
    return msg.format.split(";")[0].strip()


def needs_decoding(msg: Any) -> bool:
    """Whether the message's bytes cannot be kept as an image file as they are: a raw
    Image, or a compressed Bayer mosaic (it must be demosaiced)."""
    return not is_compressed(msg) or compressed_encoding(msg).startswith("bayer_")


def _decode(msg: Any, where: str, unchanged: bool = False) -> np.ndarray:
    import cv2

    buffer = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    flag = cv2.IMREAD_UNCHANGED if unchanged else cv2.IMREAD_COLOR
    image = cv2.imdecode(buffer, flag) if buffer.size else None
    if image is None:
        raise ImageError(f"{where}: cannot decode the compressed image ({buffer.size} bytes; "
                         "empty, corrupt or not an image)")  # fmt: skip
    return image


def bgr_from_message(msg: Any, where: str) -> np.ndarray:
    """An Image or CompressedImage as uint8 BGR (H, W, 3), the pixels training sees: a
    compressed image decoded as normalise decodes the file ingest keeps (IMREAD_COLOR:
    grey replicated, alpha dropped, 16-bit by ``to_uint8``), a raw one by
    ``pixels_from_image`` with grey replicated likewise."""
    import cv2

    if not needs_decoding(msg):
        return _decode(msg, where)
    pixels = pixels_from_image(msg, where)
    return cv2.cvtColor(pixels, cv2.COLOR_GRAY2BGR) if pixels.ndim == 2 else pixels
