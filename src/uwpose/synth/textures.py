"""Procedural surface textures from a seeded RNG, and the atlas the renderer samples.

A texture is an RGB albedo image whose rows run along the surface's ``v`` axis and
columns along ``u`` (both in metres, ``texels_per_metre`` apart). It is built from a
list of layers described in the scene YAML (``conf/scenes/*.yaml``); every random
choice comes from the generator passed in, so a seed fixes the texture.

Layer kinds (keys besides ``kind`` in brackets; their defaults: ``conf/scenes/_base.yaml``):

- ``solid`` (colour)
- ``gradient`` (axis u|v, colours: list, opacity) a slow colour ramp: a position cue
- ``mosaic`` (tile [u, v] m, palette, jitter, grout, grout_colour, stagger, opacity)
  tiles of random palette colours: a unique local pattern everywhere
- ``noise`` (scale m, amplitude, octaves) multiplicative fractal brightness noise
- ``blobs`` (count, radius [min, max] m, palette, roughness, opacity) organic patches
  (marine growth, stains, rocks)
- ``shapes`` (count, size [min, max] m, palette) large discs, squares and triangles
- ``stripes`` (axis u|v, period m, width m, colour | palette, warp m, opacity) bands
  (paint rings, sand ripples)
- ``spots`` (density per m^2, radius [min, max] m, palette) pebbles, bolts, dots
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from uwpose.errors import TextureError  # re-exported: uwpose.synth.textures.TextureError
from uwpose.synth.schema import (
    Blobs,
    Gradient,
    Mosaic,
    Noise,
    Shapes,
    Solid,
    Spots,
    Stripes,
    Texture,
)

Colour = Sequence[float]


# ----------------------------------------------------------------------------- noise


def value_noise(
    shape: tuple[int, int],
    cell_texels: float,
    rng: np.random.Generator,
    wrap_u: bool = False,
    wrap_v: bool = False,
) -> np.ndarray:
    """Smooth noise in [0, 1] with features about ``cell_texels`` apart (bicubic lattice).

    ``wrap_u`` / ``wrap_v`` make it periodic over the width / height (a cylinder's
    circumference, a tileable caustic pattern).
    """
    h, w = shape
    gw = (
        max(2, int(round(w / cell_texels))) if wrap_u else max(2, int(np.ceil(w / cell_texels)) + 1)
    )
    gh = (
        max(2, int(round(h / cell_texels))) if wrap_v else max(2, int(np.ceil(h / cell_texels)) + 1)
    )
    grid = rng.random((gh, gw), dtype=np.float32)
    pad = 2
    grid = np.pad(grid, ((pad, pad), (0, 0)), mode="wrap" if wrap_v else "reflect")
    grid = np.pad(grid, ((0, 0), (pad, pad)), mode="wrap" if wrap_u else "reflect")
    # A periodic lattice spans the texture exactly; an open one overhangs it.
    scale_u = w / gw if wrap_u else cell_texels
    scale_v = h / gh if wrap_v else cell_texels
    big = cv2.resize(
        grid,
        (int(round(grid.shape[1] * scale_u)), int(round(grid.shape[0] * scale_v))),
        interpolation=cv2.INTER_CUBIC,
    )
    y0, x0 = int(round(pad * scale_v)), int(round(pad * scale_u))
    out = big[y0 : y0 + h, x0 : x0 + w]
    if out.shape != (h, w):  # rounding at tiny sizes
        out = cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)
    return np.clip(out, 0.0, 1.0)


def fractal_noise(
    shape: tuple[int, int],
    cell_texels: float,
    rng: np.random.Generator,
    octaves: int = 3,
    wrap_u: bool = False,
    wrap_v: bool = False,
) -> np.ndarray:
    """Sum of value-noise octaves, zero mean, peak amplitude about 1."""
    total = np.zeros(shape, np.float32)
    amplitude, norm = 1.0, 0.0
    for octave in range(octaves):
        cell = max(1.5, cell_texels / 2**octave)
        total += amplitude * (value_noise(shape, cell, rng, wrap_u, wrap_v) - 0.5)
        norm += amplitude
        amplitude *= 0.5
    return total / (0.5 * norm)


# ----------------------------------------------------------------------------- layers


@dataclass
class Canvas:
    """The texture being painted: image (v rows, u columns), texel density, wrap flag."""

    image: np.ndarray
    ppm: float
    wrap_u: bool

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape[:2]

    def uv_grid(self) -> tuple[np.ndarray, np.ndarray]:
        h, w = self.shape
        u = (np.arange(w, dtype=np.float32) + 0.5) / self.ppm
        v = (np.arange(h, dtype=np.float32) + 0.5) / self.ppm
        return np.meshgrid(u, v)

    def over(self, colour: np.ndarray, alpha: np.ndarray, opacity: float = 1.0) -> None:
        a = (np.clip(alpha, 0.0, 1.0) * opacity)[..., None]
        self.image[:] = self.image * (1.0 - a) + colour * a


def _colour(value: Any, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float32)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
        raise TextureError(f"{where}: colour must be [r, g, b] in 0..1, got {value!r}")
    return arr


def _palette(colours: list | None, where: str) -> np.ndarray:
    if not colours:
        raise TextureError(f"{where}: needs a non-empty 'palette' of [r, g, b] colours")
    return np.stack([_colour(c, f"{where}.palette") for c in colours])


def _soft_disc(dist: np.ndarray, radius: float, soft: float) -> np.ndarray:
    return np.clip((radius - dist) / max(soft, 1e-6) + 0.5, 0.0, 1.0)


def _local_window(canvas: Canvas, centre: tuple[float, float], reach: float):
    """Texel window around a centre (metres) and its u, v coordinates; None if empty."""
    h, w = canvas.shape
    cu, cv_ = centre[0] * canvas.ppm, centre[1] * canvas.ppm
    r = reach * canvas.ppm + 2
    x0, x1 = int(max(0, cu - r)), int(min(w, cu + r + 1))
    y0, y1 = int(max(0, cv_ - r)), int(min(h, cv_ + r + 1))
    if x0 >= x1 or y0 >= y1:
        return None
    u = (np.arange(x0, x1, dtype=np.float32) + 0.5) / canvas.ppm
    v = (np.arange(y0, y1, dtype=np.float32) + 0.5) / canvas.ppm
    uu, vv = np.meshgrid(u, v)
    return (slice(y0, y1), slice(x0, x1)), uu, vv


def layer_solid(canvas: Canvas, spec: Solid, rng: np.random.Generator, where: str) -> None:
    canvas.image[:] = _colour(spec.colour, f"{where}.colour")


def layer_gradient(canvas: Canvas, spec: Gradient, rng: np.random.Generator, where: str) -> None:
    if len(spec.colours) < 2:
        raise TextureError(f"{where}: gradient needs at least two 'colours'")
    colours = np.stack([_colour(c, f"{where}.colours") for c in spec.colours])
    h, w = canvas.shape
    axis = spec.axis
    n = w if axis == "u" else h
    pos = np.linspace(0.0, len(colours) - 1.0, n, dtype=np.float32)
    ramp = np.stack([np.interp(pos, np.arange(len(colours)), colours[:, c]) for c in range(3)], -1)
    ramp = ramp[None, :, :] if axis == "u" else ramp[:, None, :]
    ramp = np.broadcast_to(ramp, (h, w, 3)).astype(np.float32)
    canvas.over(ramp, np.ones((h, w), np.float32), spec.opacity)


def layer_mosaic(canvas: Canvas, spec: Mosaic, rng: np.random.Generator, where: str) -> None:
    palette = _palette(spec.palette, where)
    tile = spec.tile
    tu, tv = (tile, tile) if isinstance(tile, float) else tile
    uu, vv = canvas.uv_grid()
    stagger = spec.stagger
    row = np.floor(vv / tv)
    ushift = uu + stagger * tu * (row % 2)
    col = np.floor(ushift / tu)
    n_col, n_row = int(col.max()) + 2, int(row.max()) + 2
    choice = rng.integers(0, len(palette), size=(n_row, n_col))
    jitter = spec.jitter
    shade = 1.0 + jitter * (rng.random((n_row, n_col), dtype=np.float32) * 2.0 - 1.0)
    if canvas.wrap_u:  # the last column meets the first around a cylinder
        choice[:, -1] = choice[:, 0]
    r, c = row.astype(np.int64), col.astype(np.int64) % n_col
    colours = palette[choice[r, c]] * shade[r, c][..., None]
    canvas.over(np.clip(colours, 0, 1), np.ones(canvas.shape, np.float32), spec.opacity)
    grout = spec.grout
    if grout > 0:
        fu = np.minimum(ushift - col * tu, (col + 1) * tu - ushift)
        fv = np.minimum(vv - row * tv, (row + 1) * tv - vv)
        line = _soft_disc(np.minimum(fu, fv), grout / 2, 0.7 / canvas.ppm)
        colour = _colour(spec.grout_colour, f"{where}.grout_colour")
        canvas.over(colour, line)


def layer_noise(canvas: Canvas, spec: Noise, rng: np.random.Generator, where: str) -> None:
    cell = spec.scale * canvas.ppm
    n = fractal_noise(canvas.shape, cell, rng, spec.octaves, canvas.wrap_u)
    amplitude = spec.amplitude
    if spec.colour is not None:  # tinted noise: blend towards a colour where the noise is high
        colour = _colour(spec.colour, f"{where}.colour")
        canvas.over(colour, np.clip(n * amplitude, 0, 1))
    else:
        canvas.image *= np.clip(1.0 + amplitude * n, 0.0, 2.0)[..., None]


def layer_blobs(canvas: Canvas, spec: Blobs, rng: np.random.Generator, where: str) -> None:
    palette = _palette(spec.palette, where)
    rmin, rmax = spec.radius
    roughness, opacity = spec.roughness, spec.opacity
    h, w = canvas.shape
    width_m, height_m = w / canvas.ppm, h / canvas.ppm
    for _ in range(spec.count):
        radius = float(rng.uniform(rmin, rmax))
        centre = (float(rng.uniform(0, width_m)), float(rng.uniform(0, height_m)))
        colour = palette[rng.integers(len(palette))]
        window = _local_window(canvas, centre, radius * (1 + roughness) + 0.01)
        if window is None:
            continue
        sl, uu, vv = window
        dist = np.hypot(uu - centre[0], vv - centre[1])
        wobble = fractal_noise(uu.shape, max(2.0, radius * canvas.ppm / 2), rng, 2)
        canvas.image[sl] = _blend(
            canvas.image[sl],
            colour,
            _soft_disc(dist, radius * (1 + roughness * wobble), 1.5 / canvas.ppm),
            opacity,
        )


def layer_shapes(canvas: Canvas, spec: Shapes, rng: np.random.Generator, where: str) -> None:
    palette = _palette(spec.palette, where)
    smin, smax = spec.size
    h, w = canvas.shape
    width_m, height_m = w / canvas.ppm, h / canvas.ppm
    soft = 1.0 / canvas.ppm
    for _ in range(spec.count):
        size = float(rng.uniform(smin, smax))
        centre = (float(rng.uniform(0, width_m)), float(rng.uniform(0, height_m)))
        colour = palette[rng.integers(len(palette))]
        window = _local_window(canvas, centre, size)
        if window is None:
            continue
        sl, uu, vv = window
        du, dv = uu - centre[0], vv - centre[1]
        angle = float(rng.uniform(0, np.pi))
        ru = du * np.cos(angle) + dv * np.sin(angle)
        rv = -du * np.sin(angle) + dv * np.cos(angle)
        kind = int(rng.integers(3))
        if kind == 0:  # disc
            alpha = _soft_disc(np.hypot(du, dv), size / 2, soft)
        elif kind == 1:  # square
            alpha = _soft_disc(np.maximum(np.abs(ru), np.abs(rv)), size / 2, soft)
        else:  # triangle: intersection of three half planes
            d = np.full(du.shape, -np.inf, np.float32)
            for k in range(3):
                a = angle + 2 * np.pi * k / 3
                d = np.maximum(d, du * np.cos(a) + dv * np.sin(a))
            alpha = _soft_disc(d, size / 4, soft)
        canvas.image[sl] = _blend(canvas.image[sl], colour, alpha, spec.opacity)


def layer_stripes(canvas: Canvas, spec: Stripes, rng: np.random.Generator, where: str) -> None:
    period = spec.period
    width = period / 2 if spec.width is None else spec.width
    uu, vv = canvas.uv_grid()
    coord = uu if spec.axis == "u" else vv
    warp = spec.warp
    if warp > 0:
        cell = (period * 3 if spec.warp_scale is None else spec.warp_scale) * canvas.ppm
        coord = coord + warp * fractal_noise(canvas.shape, cell, rng, 2, canvas.wrap_u)
    phase = float(rng.uniform(0, period)) if spec.random_phase else 0.0
    frac = np.mod(coord + phase, period)
    alpha = _soft_disc(np.abs(frac - period / 2), width / 2, 1.0 / canvas.ppm)
    if spec.palette is not None:  # each band its own colour
        palette = _palette(spec.palette, where)
        band = np.floor((coord + phase) / period).astype(np.int64)
        picks = rng.integers(0, len(palette), size=band.max() - band.min() + 1)
        colour = palette[picks[band - band.min()]]
    else:
        colour = _colour(spec.colour, f"{where}.colour")
    canvas.over(colour, alpha, spec.opacity)


def layer_spots(canvas: Canvas, spec: Spots, rng: np.random.Generator, where: str) -> None:
    palette = _palette(spec.palette, where)
    rmin, rmax = spec.radius
    h, w = canvas.shape
    area = (w / canvas.ppm) * (h / canvas.ppm)
    count = int(rng.poisson(spec.density * area))
    if count == 0:
        return
    cu = rng.uniform(0, w, count)
    cv_ = rng.uniform(0, h, count)
    radius = rng.uniform(rmin, rmax, count) * canvas.ppm
    picks = rng.integers(0, len(palette), count)
    # Spots are small: paint with cv2.circle (antialiased) on a mask per colour.
    for k in range(len(palette)):
        mask = np.zeros((h, w), np.uint8)
        for x, y, r in zip(cu[picks == k], cv_[picks == k], radius[picks == k], strict=True):
            cv2.circle(
                mask, (int(x * 16), int(y * 16)), max(1, int(r * 16)), 255, -1, cv2.LINE_AA, 4
            )
        canvas.over(palette[k], mask.astype(np.float32) / 255.0, spec.opacity)


def _blend(region: np.ndarray, colour: np.ndarray, alpha: np.ndarray, opacity: float) -> np.ndarray:
    a = (alpha * opacity)[..., None]
    return region * (1.0 - a) + colour * a


LAYERS = {
    "solid": layer_solid,
    "gradient": layer_gradient,
    "mosaic": layer_mosaic,
    "noise": layer_noise,
    "blobs": layer_blobs,
    "shapes": layer_shapes,
    "stripes": layer_stripes,
    "spots": layer_spots,
}


def make_texture(
    spec: Texture,
    size_m: tuple[float, float],
    ppm: float,
    rng: np.random.Generator,
    where: str,
    wrap_u: bool = False,
) -> np.ndarray:
    """Paint a texture of ``size_m = (u extent, v extent)`` metres from its layer list."""
    w = max(2, int(np.ceil(size_m[0] * ppm)))
    h = max(2, int(np.ceil(size_m[1] * ppm)))
    base = _colour(spec.base, f"{where}.base")
    canvas = Canvas(np.broadcast_to(base, (h, w, 3)).astype(np.float32).copy(), ppm, wrap_u)
    for i, layer in enumerate(spec.layers):
        LAYERS[layer.kind](canvas, layer, rng, f"{where}.layers[{i}]")
    return np.clip(canvas.image, 0.0, 1.0)


# ----------------------------------------------------------------------------- markers

ARUCO_DICTIONARY = "DICT_4X4_50"
MARKER_CELLS = 6  # 4x4 code + 1-cell black border on each side
QUIET_CELLS = 1  # white margin around the black border


def marker_pattern(marker_id: int) -> np.ndarray:
    """ArUco DICT_4X4_50 marker as a 0/1 array, MARKER_CELLS square, row 0 = top."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICTIONARY))
    return (cv2.aruco.generateImageMarker(dictionary, int(marker_id), MARKER_CELLS) > 127).astype(
        np.float32
    )


def paint_marker(
    texture: np.ndarray, ppm: float, centre_uv: tuple[float, float], size: float, marker_id: int
) -> None:
    """Paint a marker (black side ``size`` m) with its white quiet zone, readable from the front.

    Texture rows grow with v, but a viewer facing the front sees v pointing up, so the
    pattern's top row goes to the largest v.
    """
    cell = size / MARKER_CELLS
    pattern = np.pad(marker_pattern(marker_id), QUIET_CELLS, constant_values=1.0)[::-1]
    full = size + 2 * QUIET_CELLS * cell
    h, w = texture.shape[:2]
    x0 = (centre_uv[0] - full / 2) * ppm
    y0 = (centre_uv[1] - full / 2) * ppm
    # Nearest-cell lookup at texel centres keeps the cell edges exact at any ppm.
    xs = np.arange(max(0, int(np.floor(x0))), min(w, int(np.ceil(x0 + full * ppm))))
    ys = np.arange(max(0, int(np.floor(y0))), min(h, int(np.ceil(y0 + full * ppm))))
    if xs.size == 0 or ys.size == 0:
        raise TextureError(f"marker {marker_id} at {centre_uv} lies outside its surface")
    cx = np.floor(((xs + 0.5) - x0) / (cell * ppm)).astype(np.int64)
    cy = np.floor(((ys + 0.5) - y0) / (cell * ppm)).astype(np.int64)
    inside_x, inside_y = (cx >= 0) & (cx < pattern.shape[1]), (cy >= 0) & (cy < pattern.shape[0])
    xs, cx, ys, cy = xs[inside_x], cx[inside_x], ys[inside_y], cy[inside_y]
    values = pattern[np.ix_(cy, cx)] * 0.9 + 0.03  # printed black is not 0, white not 1
    texture[np.ix_(ys, xs)] = values[..., None]


# ----------------------------------------------------------------------------- atlas


@dataclass(frozen=True)
class AtlasTile:
    """Where one texture lies in the atlas: texel (x0, y0) of its (0, 0), size and density."""

    x0: int
    y0: int
    width: int
    height: int
    ppm: float
    wrap_u: bool


ATLAS_PAD = 2  # texels of edge (or wrap) padding around each tile for bilinear lookups
ATLAS_MAX_WIDTH = 8192


def pack_atlas(
    textures: list[np.ndarray], ppms: list[float], wraps: list[bool]
) -> tuple[np.ndarray, list[AtlasTile]]:
    """Shelf-pack textures into one float32 image; cv2.remap then samples all at once."""
    order = sorted(range(len(textures)), key=lambda i: -textures[i].shape[0])
    width = min(ATLAS_MAX_WIDTH, max(t.shape[1] for t in textures) + 2 * ATLAS_PAD)
    placements: dict[int, tuple[int, int]] = {}
    x = y = shelf = 0
    for i in order:
        th, tw = textures[i].shape[0] + 2 * ATLAS_PAD, textures[i].shape[1] + 2 * ATLAS_PAD
        if tw > width:
            raise TextureError(f"texture of {tw} texels is wider than the atlas limit {width}")
        if x + tw > width:
            x, y, shelf = 0, y + shelf, 0
        placements[i] = (x, y)
        x, shelf = x + tw, max(shelf, th)
    height = y + shelf
    if height >= 32767 or width >= 32767:
        raise TextureError("textures too large for one atlas: lower texels_per_metre")
    atlas = np.zeros((height, width, 3), np.float32)
    tiles: list[AtlasTile] = []
    for i, tex in enumerate(textures):
        px, py = placements[i]
        padded = np.pad(tex, ((ATLAS_PAD, ATLAS_PAD), (ATLAS_PAD, ATLAS_PAD), (0, 0)), mode="edge")
        if wraps[i]:
            padded[:, :ATLAS_PAD] = padded[:, -2 * ATLAS_PAD : -ATLAS_PAD]
            padded[:, -ATLAS_PAD:] = padded[:, ATLAS_PAD : 2 * ATLAS_PAD]
        atlas[py : py + padded.shape[0], px : px + padded.shape[1]] = padded
        tiles.append(
            AtlasTile(px + ATLAS_PAD, py + ATLAS_PAD, tex.shape[1], tex.shape[0], ppms[i], wraps[i])
        )
    return atlas, tiles


def prefilter(texture: np.ndarray, sigma_texels: float) -> np.ndarray:
    """Gaussian prefilter against aliasing when a pixel covers several texels."""
    if sigma_texels < 0.3:
        return texture
    return cv2.GaussianBlur(texture, (0, 0), sigma_texels, borderType=cv2.BORDER_REFLECT)


def caustic_pattern(size: int, rng: np.random.Generator) -> np.ndarray:
    """Tileable caustic-like network in [0, 1]: bright ridges along the zero crossings
    of a smooth noise field (the focal lines of a wavy surface look like that)."""
    a = fractal_noise((size, size), size / 4, rng, 2, wrap_u=True, wrap_v=True)
    ridge = np.clip(1.0 - 2.5 * np.abs(a), 0.0, 1.0) ** 3
    return (ridge / max(float(ridge.max()), 1e-6)).astype(np.float32)
