"""uwpose.rosbag_io's image pixels: every sensor_msgs/Image encoding, built here from a known
image (mosaiced for Bayer, packed for YUV), decoded, and checked against OpenCV's own
conversion and against the image it was made from."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from uwpose.errors import RecordingError
from uwpose.rosbag_io import (
    GENERIC_ENCODINGS,
    NAMED_ENCODINGS,
    bgr_from_message,
    needs_decoding,
    pixels_from_image,
    to_uint8,
)

TS = get_typestore(Stores.ROS2_HUMBLE)
H, W = 24, 32


def _smooth_bgr() -> np.ndarray:
    """Slow colour gradients, R and B unlike each other (a swapped Bayer pattern shows)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    b = 40 + 150 * x / W
    g = 90 + 60 * np.sin(y / H * np.pi) + 30 * x / W
    r = 210 - 140 * y / H
    return np.round(np.dstack([b, g, r])).astype(np.uint8)


BGR = _smooth_bgr()
GREY = cv2.cvtColor(BGR, cv2.COLOR_BGR2GRAY)
LOW = np.random.default_rng(0).integers(0, 256, BGR.shape, dtype=np.uint16)
BGR16 = BGR.astype(np.uint16) * 256 + LOW  # 16-bit pixels whose high byte is BGR
GREY16 = GREY.astype(np.uint16) * 256 + LOW[..., 0]
ALPHA = np.full((H, W, 1), 77, np.uint8)
ALPHA16 = np.full((H, W, 1), 1234, np.uint16)


def mosaic(bgr: np.ndarray, pattern: str) -> np.ndarray:
    """The Bayer mosaic of ``bgr``: ``pattern`` names the colours of the top-left 2 x 2."""
    out = np.empty(bgr.shape[:2], bgr.dtype)
    for (dy, dx), colour in zip(((0, 0), (0, 1), (1, 0), (1, 1)), pattern, strict=True):
        out[dy::2, dx::2] = bgr[dy::2, dx::2, "bgr".index(colour)]
    return out


def _nv(bgr: np.ndarray, order: str) -> np.ndarray:
    """NV12 (``order`` "uv") or NV21 ("vu"): the Y plane, then interleaved chroma."""
    i420 = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)
    y = i420[:H]
    u = i420[H : H + H // 4].reshape(H // 2, W // 2)
    v = i420[H + H // 4 :].reshape(H // 2, W // 2)
    first, second = (u, v) if order == "uv" else (v, u)
    return np.vstack([y, np.dstack([first, second]).reshape(H // 2, W)])


def _cases() -> dict[str, tuple[np.ndarray, np.ndarray, bool]]:
    """encoding -> (message pixels, OpenCV's conversion of them, exact: equals BGR/GREY)."""
    cases: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {
        "bgr8": (BGR, BGR, True),
        "rgb8": (BGR[..., ::-1], BGR, True),
        "bgra8": (np.dstack([BGR, ALPHA]), BGR, True),
        "rgba8": (np.dstack([BGR[..., ::-1], ALPHA]), BGR, True),
        "mono8": (GREY, GREY, True),
        "bgr16": (BGR16, BGR, True),
        "rgb16": (BGR16[..., ::-1], BGR, True),
        "bgra16": (np.dstack([BGR16, ALPHA16]), BGR, True),
        "rgba16": (np.dstack([BGR16[..., ::-1], ALPHA16]), BGR, True),
        "mono16": (GREY16, GREY, True),
        "8UC1": (GREY, GREY, True),
        "8UC3": (BGR, BGR, True),  # generic 3 channels are BGR, as cv_bridge reads them
        "8UC4": (np.dstack([BGR, ALPHA]), BGR, True),
        "16UC1": (GREY16, GREY, True),
        "16UC3": (BGR16, BGR, True),
        "16UC4": (np.dstack([BGR16, ALPHA16]), BGR, True),
    }
    for pattern in ("rggb", "bggr", "gbrg", "grbg"):
        code = getattr(cv2, f"COLOR_Bayer{pattern.upper()}2BGR")
        mosaic8, mosaic16 = mosaic(BGR, pattern), mosaic(BGR16, pattern)
        cases[f"bayer_{pattern}8"] = (mosaic8, cv2.cvtColor(mosaic8, code), False)
        cases[f"bayer_{pattern}16"] = (mosaic16, cv2.cvtColor(mosaic16, code) >> 8, False)
    for names, pack, unpack in (
        (("yuv422", "uyvy"), cv2.COLOR_BGR2YUV_UYVY, cv2.COLOR_YUV2BGR_UYVY),
        (("yuv422_yuy2", "yuyv"), cv2.COLOR_BGR2YUV_YUY2, cv2.COLOR_YUV2BGR_YUY2),
    ):
        packed = cv2.cvtColor(BGR, pack)
        for name in names:
            cases[name] = (packed, cv2.cvtColor(packed, unpack), False)
    for name, order, code in (
        ("nv12", "uv", cv2.COLOR_YUV2BGR_NV12),
        ("nv21", "vu", cv2.COLOR_YUV2BGR_NV21),
    ):
        planes = _nv(BGR, order)
        cases[name] = (planes, cv2.cvtColor(planes, code), False)
    return cases


CASES = _cases()


def image_msg(encoding: str, pixels: np.ndarray, pad: int = 0, bigendian: bool = False):
    """A sensor_msgs/Image of ``pixels`` with ``pad`` bytes of padding after each row."""
    if pixels.dtype == np.uint16:
        pixels = pixels.astype(">u2" if bigendian else "<u2")
    rows = np.frombuffer(np.ascontiguousarray(pixels).tobytes(), np.uint8)
    rows = rows.reshape(pixels.shape[0], -1)
    data = np.hstack([rows, np.full((rows.shape[0], pad), 0xEE, np.uint8)])
    header = TS.types["std_msgs/msg/Header"](
        stamp=TS.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="cam"
    )
    return TS.types["sensor_msgs/msg/Image"](
        header=header,
        height=H,
        width=W,
        encoding=encoding,
        is_bigendian=int(bigendian),
        step=data.shape[1],
        data=data.reshape(-1),
    )


def test_every_encoding_is_tested() -> None:
    assert set(CASES) == set(NAMED_ENCODINGS + GENERIC_ENCODINGS)


@pytest.mark.parametrize("pad", [0, 6])
@pytest.mark.parametrize("encoding", sorted(CASES))
def test_every_encoding_decodes_as_opencv_converts_it(encoding: str, pad: int) -> None:
    pixels, expected, exact = CASES[encoding]
    msg = image_msg(encoding, pixels, pad)
    decoded = pixels_from_image(msg, "bag: topic /cam, message 0")
    assert decoded.dtype == np.uint8 and decoded.shape == expected.shape
    np.testing.assert_array_equal(decoded, expected)
    truth = GREY if decoded.ndim == 2 else BGR
    error = np.abs(decoded.astype(int) - truth.astype(int))
    if exact:
        assert error.max() == 0
    else:  # inside the 2-pixel border the smooth image comes back within what bilinear
        # demosaicing (1 level here) and chroma subsampling (4:2:2 3, 4:2:0 11) cost; a
        # swapped Bayer pattern or chroma order is off by 100 levels or more
        bound = 2 if encoding.startswith("bayer") else 12 if encoding in ("nv12", "nv21") else 4
        assert error[2:-2, 2:-2].max() <= bound
    assert needs_decoding(msg)
    bgr = bgr_from_message(msg, "where")
    assert bgr.shape == (H, W, 3)
    np.testing.assert_array_equal(bgr, cv2.cvtColor(decoded, cv2.COLOR_GRAY2BGR) if
                                  decoded.ndim == 2 else decoded)  # fmt: skip


@pytest.mark.parametrize("encoding", ["rgb16", "mono16", "bayer_grbg16"])
def test_big_endian_16_bit_images(encoding: str) -> None:
    pixels, expected, _ = CASES[encoding]
    msg = image_msg(encoding, pixels, bigendian=True)
    np.testing.assert_array_equal(pixels_from_image(msg, "where"), expected)


def test_16_bit_keeps_the_high_byte_as_opencv_reads_a_16_bit_png() -> None:
    values = np.array([[0, 255, 256, 383, 32767, 32768, 65279, 65280, 65535]], np.uint16)
    png = cv2.imencode(".png", values)[1]
    as_normalise_reads_it = cv2.imdecode(png, cv2.IMREAD_COLOR)[..., 0]
    np.testing.assert_array_equal(to_uint8(values), as_normalise_reads_it)
    np.testing.assert_array_equal(to_uint8(values), [[0, 0, 1, 1, 127, 128, 254, 255, 255]])


def _with(msg, **fields):
    values = {k: getattr(msg, k) for k in ("header", "height", "width", "encoding")}
    values |= {k: getattr(msg, k) for k in ("is_bigendian", "step", "data")}
    return TS.types["sensor_msgs/msg/Image"](**(values | fields))


def test_wrong_sizes_and_encodings_name_the_message_and_the_field() -> None:
    where = "dive.mcap: topic /cam/image_raw, message 3"
    rgb = image_msg("rgb8", CASES["rgb8"][0])
    with pytest.raises(RecordingError, match=rf"^{where}: step: 95 bytes per row, expected "
                       r"at least 96 \(width 32 x 3 bytes per pixel of rgb8\)$"):  # fmt: skip
        pixels_from_image(_with(rgb, step=95), where)
    with pytest.raises(RecordingError, match=rf"^{where}: data: 2303 bytes, expected 2304 "
                       r"\(step 96 x 24 rows\)$"):  # fmt: skip
        pixels_from_image(_with(rgb, data=rgb.data[:-1]), where)
    nv12 = image_msg("nv12", CASES["nv12"][0])
    with pytest.raises(RecordingError, match=r"data: 767 bytes, expected 1152 \(step 32 x 36"):
        pixels_from_image(_with(nv12, data=nv12.data[:767]), where)
    with pytest.raises(RecordingError, match=r"width, height: image is 32 x 0"):
        pixels_from_image(_with(rgb, height=0, data=rgb.data[:0]), where)
    for encoding in ("32FC1", "16SC1", "8UC2", "nv24", "jpeg"):
        with pytest.raises(RecordingError, match=rf"^{where}: encoding: unsupported image "
                           rf"encoding '{encoding}'; expected one of rgb8, .*bayer_rggb8, "
                           r".*nv21, 8UC1, .*16UC4$"):  # fmt: skip
            pixels_from_image(_with(rgb, encoding=encoding), where)
    odd = image_msg("yuv422", CASES["yuv422"][0][:, :-1])
    odd = _with(odd, width=W - 1)
    with pytest.raises(RecordingError, match=rf"^{where}: cannot convert the yuv422 image"):
        pixels_from_image(odd, where)


def _compressed(fmt: str, data: bytes):
    header = TS.types["std_msgs/msg/Header"](
        stamp=TS.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="cam"
    )
    return TS.types["sensor_msgs/msg/CompressedImage"](
        header=header, format=fmt, data=np.frombuffer(data, np.uint8)
    )


@pytest.mark.parametrize("encoding", ["bayer_gbrg8", "bayer_rggb16"])
def test_a_compressed_bayer_mosaic_is_demosaiced(encoding: str) -> None:
    pixels, expected, _ = CASES[encoding]
    png = cv2.imencode(".png", pixels)[1].tobytes()
    msg = _compressed(f"{encoding}; png compressed {encoding}", png)
    assert needs_decoding(msg)
    np.testing.assert_array_equal(pixels_from_image(msg, "where"), expected)
    np.testing.assert_array_equal(bgr_from_message(msg, "where"), expected)


def test_compressed_images_decode_as_normalise_reads_the_file_ingest_keeps() -> None:
    jpeg = cv2.imencode(".jpg", BGR)[1].tobytes()
    for fmt in ("jpeg", "bgr8; jpeg compressed bgr8", "rgb8; jpeg compressed bgr8"):
        msg = _compressed(fmt, jpeg)
        assert not needs_decoding(msg)  # ingest writes the bytes as they are
        np.testing.assert_array_equal(
            bgr_from_message(msg, "where"), cv2.imdecode(np.frombuffer(jpeg, np.uint8), 1)
        )
    grey16 = _compressed("mono16; png compressed mono16", cv2.imencode(".png", GREY16)[1])
    np.testing.assert_array_equal(bgr_from_message(grey16, "w"), np.dstack([GREY] * 3))
    with pytest.raises(ValueError, match=r"^w: cannot decode the compressed image \(9 bytes"):
        bgr_from_message(_compressed("jpeg", b"not a jpg"), "w")
