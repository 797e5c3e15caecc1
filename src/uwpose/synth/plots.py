"""preview.png (a contact sheet) and trajectory.png (top view) of a recording."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    out = tile.copy()
    scale = max(0.3, tile.shape[1] / 400)
    cv2.rectangle(out, (0, 0), (tile.shape[1], int(16 * scale + 6)), (0, 0, 0), -1)
    cv2.putText(
        out,
        text,
        (3, int(13 * scale + 2)),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale * 0.9,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    return out


def contact_sheet(rows: list[list[tuple[np.ndarray, str]]], tile_width: int) -> np.ndarray:
    """RGB rows of labelled tiles, each resized to ``tile_width`` (rows may be short)."""
    tiles = [
        [
            (
                cv2.resize(
                    img,
                    (tile_width, int(round(img.shape[0] * tile_width / img.shape[1]))),
                    interpolation=cv2.INTER_AREA,
                ),
                label,
            )
            for img, label in row
        ]
        for row in rows
    ]
    height = max(t[0].shape[0] for row in tiles for t in row)
    columns = max(len(row) for row in tiles)
    gap = 2
    sheet = np.full((len(rows) * (height + gap), columns * (tile_width + gap), 3), 255, np.uint8)
    for r, row in enumerate(tiles):
        for c, (img, label) in enumerate(row):
            y, x = r * (height + gap), c * (tile_width + gap)
            sheet[y : y + img.shape[0], x : x + tile_width] = _label(img, label)
    return sheet


def write_png(path: Path, rgb: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    path.write_bytes(data.tobytes())


def trajectory_plot(
    path: Path,
    passes: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    outline: list[np.ndarray],
    title: str,
) -> None:
    """Top view (x-y) of every pass (path, image positions, viewing direction) and height."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uwpose.geometry import matrix_from_quat

    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 4.8), gridspec_kw={"width_ratios": [1.3, 1]})
    for poly in outline:
        top.plot(poly[:, 0], poly[:, 1], color="0.5", lw=1)
    colours = {"train": "tab:blue", "val": "tab:orange", "test": "tab:green"}
    for name, (pos, quat, frames) in passes.items():
        colour = colours.get(name)
        top.plot(pos[:, 0], pos[:, 1], lw=0.7, color=colour, label=f"{name} ({len(frames)} frames)")
        top.plot(frames[:, 0], frames[:, 1], ".", ms=2, color=colour)
        step = max(1, len(pos) // 40)
        forward = matrix_from_quat(quat[::step])[:, :, 2]  # optical z in the world
        scale = 0.06 * max(np.ptp(pos[:, 0]), np.ptp(pos[:, 1]), 0.05)
        top.quiver(
            pos[::step, 0],
            pos[::step, 1],
            forward[:, 0],
            forward[:, 1],
            color=colour,
            angles="xy",
            scale=1 / scale,
            scale_units="xy",
            width=0.003,
            alpha=0.6,
        )
        side.plot(np.linspace(0, 1, len(pos)), pos[:, 2], lw=0.8, color=colour, label=name)
    top.set_aspect("equal")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_title(f"{title}: top view (arrows: viewing direction)")
    top.legend(loc="best", fontsize=8)
    side.set_xlabel("fraction of pass")
    side.set_ylabel("z (m)")
    side.set_title("height")
    fig.tight_layout()
    # No software/date metadata: the PNG bytes stay the same from run to run.
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)
