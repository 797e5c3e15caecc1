"""Write source images into the staging dataset directory, checked but not re-encoded.

Compressed bytes (JPEG/PNG from a bag, files of a folder format) are written as they
are; each one is decoded at 1/8 scale first (cheap with libjpeg's DCT scaling), so a
corrupt or truncated image stops ingestion with its source named. Only decoded pixels
(raw ``sensor_msgs/Image`` messages and compressed Bayer mosaics, converted to 8 bits by
uwpose.rosbag_io) need encoding, and they are written as lossless PNG.

Checking and writing run on a few worker threads (OpenCV and file writes release
the GIL) while the reader deserialises the next messages; ``flush`` waits for them
and raises the first failure, so callers flush before touching the files.

Every image written advances the progress bar of its sequence (uwpose.log.progress):
one bar per sequence, with a total where the reader announced one (``expect``).
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np

from uwpose import log
from uwpose.errors import ImageError

_MAGIC = ((b"\xff\xd8\xff", ".jpg"), (b"\x89PNG\r\n\x1a\n", ".png"), (b"BM", ".bmp"))
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")  # image files a folder format copies


def image_extension(data: bytes | memoryview | np.ndarray) -> str | None:
    head = bytes(memoryview(data)[:8])
    for magic, ext in _MAGIC:
        if head.startswith(magic):
            return ext
    return None


class ImageSink:
    """Places images under ``root/images/<camera>/<sequence>/`` and remembers their sizes."""

    def __init__(self, root: Path, workers: int = 0) -> None:
        self.root = Path(root)
        self.sizes: dict[str, tuple[int, int]] = {}  # camera -> (width, height), first image
        self._dirs: set[Path] = set()
        self._pool = ThreadPoolExecutor(workers, "ingest-io") if workers > 0 else None
        self._pending: deque[Future] = deque()
        self._max_pending = 8 * max(workers, 1)  # bounds the image bytes held in memory
        self._expected: dict[str, int] = {}  # sequence -> images announced by the reader
        self._bar: Any = None
        self._bar_sequence: str | None = None

    def __enter__(self) -> ImageSink:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._close_bar()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def flush(self) -> None:
        """Wait for every queued image; raise the first failure."""
        self._close_bar()  # reading is over: removals and renames follow
        while self._pending:
            self._pending.popleft().result()

    def expect(self, sequence: str, images: int) -> None:
        """How many images ``sequence`` will bring: the total of its progress bar."""
        self._expected[sequence] = images

    def _advance(self, sequence: str) -> None:
        if sequence != self._bar_sequence:
            self._close_bar()
            total = self._expected.get(sequence)
            self._bar = log.progress(desc=f"ingest {sequence}", total=total, unit="img")
            self._bar_sequence = sequence
        self._bar.update()

    def _close_bar(self) -> None:
        if self._bar is not None:
            self._bar.close()
        self._bar, self._bar_sequence = None, None

    def _submit(self, job: Callable[..., None], *args: object) -> None:
        if self._pool is None:
            job(*args)
            return
        self._pending.append(self._pool.submit(job, *args))
        while len(self._pending) > self._max_pending:
            self._pending.popleft().result()

    def _target(self, camera: str, sequence: str, name: str) -> tuple[Path, str]:
        rel = f"images/{camera}/{sequence}/{name}"
        path = self.root / rel
        if path.parent not in self._dirs:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._dirs.add(path.parent)
        return path, rel

    def _check(self, camera: str, data: bytes | memoryview | np.ndarray, where: str) -> str:
        ext = image_extension(data)
        buffer = np.frombuffer(data, dtype=np.uint8)
        first = camera not in self.sizes
        flags = cv2.IMREAD_UNCHANGED if first else cv2.IMREAD_REDUCED_GRAYSCALE_8
        image = cv2.imdecode(buffer, flags) if ext else None
        if image is None:
            raise ImageError(
                f"{where}: corrupt or unsupported compressed image ({buffer.size} bytes; "
                "expected a complete JPEG or PNG)"
            )
        if first:
            self.sizes[camera] = (int(image.shape[1]), int(image.shape[0]))
        return ext

    def write_encoded(
        self,
        camera: str,
        sequence: str,
        stem: str,
        data: bytes | memoryview | np.ndarray,
        where: str,
    ) -> str:
        """Check and write compressed image bytes as they are; return the relative path."""
        ext = self._check(camera, data, where)
        path, rel = self._target(camera, sequence, stem + ext)
        with open(path, "wb") as handle:
            handle.write(data)
        self._advance(sequence)
        return rel

    def write_pixels(
        self, camera: str, sequence: str, stem: str, pixels: np.ndarray, where: str
    ) -> str:
        """Encode decoded pixels (uint8 BGR or grey) losslessly as PNG."""
        ok, encoded = cv2.imencode(".png", pixels)
        if not ok:
            raise ImageError(f"{where}: cannot encode image of shape {pixels.shape} as PNG")
        self.sizes.setdefault(camera, (int(pixels.shape[1]), int(pixels.shape[0])))
        path, rel = self._target(camera, sequence, stem + ".png")
        with open(path, "wb") as handle:
            handle.write(encoded)
        self._advance(sequence)
        return rel

    def copy_file(self, camera: str, sequence: str, stem: str, source: Path) -> str:
        """Copy an image file of a folder format, checked like bag images."""
        try:
            data = source.read_bytes()
        except FileNotFoundError:
            raise ImageError(f"{source}: image file not found") from None
        return self.write_encoded(camera, sequence, stem, data, str(source))

    def remove(self, rel: str) -> None:
        self.flush()
        (self.root / rel).unlink()

    def rename(self, rel: str, stem: str) -> str:
        """Give an image a new file stem in its folder; return the new relative path."""
        self.flush()
        old = Path(rel)
        new = old.with_name(stem + old.suffix).as_posix()
        os.replace(self.root / rel, self.root / new)
        return new
