"""Scenes described in data: analytic primitives, their textured parts and the markers.

A scene file (``conf/scenes/<name>.yaml``) lists ``objects``; each object is one
primitive whose surfaces ("parts") carry a procedural texture (see
``uwpose.synth.textures``). Primitives:

- ``room``: an axis-aligned box seen from inside (a tank: walls, floor and the water
  surface as ceiling); faces ``floor``, ``ceiling``, ``wall_xneg``, ``wall_xpos``,
  ``wall_yneg``, ``wall_ypos``. The camera must stay inside it.
- ``box``: a solid box seen from outside, ``centre``, ``size``, optional ``yaw_deg``;
  faces ``xneg``..``zpos``.
- ``rect``: a two-sided rectangle, ``origin`` corner and edge vectors ``u``, ``v``.
- ``cylinder``: ``base`` centre, ``axis``, ``radius``, ``height``, ``caps``; parts
  ``side`` (texture wraps around), ``bottom``, ``top``.
- ``ellipsoid``: ``centre``, ``radii`` [a, b, c], optional ``yaw_deg`` (rocks, boulders).
- ``mesh``: a triangle mesh from an OBJ ``file``, placed by ``position``,
  ``rotation_deg`` and ``scale`` (``uwpose.synth.mesh``): a user's own structure.

Every part is textured in its own (u, v) metres; a rectangle's front is the side its
normal u x v points to, where u reads to the right and v up. ``markers`` are ArUco
DICT_4X4_50 squares painted onto planar parts, with known world corners (the test
that poses and images agree projects them).

A scene file is checked against ``uwpose.synth.schema.SceneSpec`` after its objects,
textures and layers are merged over ``conf/scenes/_base.yaml``, the one place their
defaults live (``uwpose.synth.settings.scene_spec``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from uwpose.errors import SceneError  # re-exported: uwpose.synth.scene.SceneError
from uwpose.synth import schema
from uwpose.synth import textures as tex
from uwpose.synth.schema import Face, LightingSpec, MarkerSpec, SceneSpec, Texture

EPS_T = 1e-4  # rays start this far from the camera centre (m)
_I16 = [np.int16(k) for k in range(6)]  # typed part numbers: int16 planes stay int16


def finite_vector(value: Any, where: str, n: int = 3) -> np.ndarray:
    """``value`` as ``n`` finite float64 numbers, or a SceneError naming ``where``."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise SceneError(f"{where}: expected {n} finite numbers, got {value!r}")
    return arr


def _positive(value: Any, where: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise SceneError(f"{where}: expected a positive number, got {value!r}") from None
    if not np.isfinite(number) or number <= 0:
        raise SceneError(f"{where}: expected a positive number, got {value!r}")
    return number


IDENTITY = np.eye(3)  # the one frame object of unrotated primitives (checked with `is`)
IDENTITY.setflags(write=False)


def _yaw_matrix(yaw_deg: float) -> np.ndarray:
    if yaw_deg % 360.0 == 0.0:
        return IDENTITY
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _frame_from_axis(axis: np.ndarray) -> np.ndarray:
    """Rotation whose third column is ``axis`` (unit): a local frame for a cylinder."""
    a = axis / np.linalg.norm(axis)
    if np.allclose(a, [0.0, 0.0, 1.0]):
        return IDENTITY
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(a, e1), a], axis=1)


# ----------------------------------------------------------------------------- parts


@dataclass
class Part:
    """One textured surface: its texture spec and size, and how to find (u, v, normal)."""

    name: str
    texture: Texture
    size_m: tuple[float, float]
    wrap_u: bool = False
    emission: float = 0.0  # radiance the surface emits (water surface lit from above)
    caustics: bool = False  # receives caustics (an up-facing floor or seabed)
    ppm: float = 0.0  # texels per metre; 0 = the scene default
    index: int = -1  # global part id, set by the scene

    def surface(self, px: np.ndarray, py: np.ndarray, pz: np.ndarray):
        raise NotImplementedError


@dataclass
class PlanarPart(Part):
    """A rectangle ``origin + u*U + v*V`` with unit U, V (u in [0, size_u], v in [0, size_v])."""

    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_u: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0]))
    axis_v: np.ndarray = field(default_factory=lambda: np.array([0, 1.0, 0]))

    @cached_property
    def normal(self) -> np.ndarray:
        # Cached (the axes are fixed): np.cross costs more than a small part's frame work.
        return np.cross(self.axis_u, self.axis_v)

    def surface(self, px, py, pz):
        # Python floats, not numpy float64 scalars: those would upcast float32 arrays.
        o, a, b, n = (x.tolist() for x in (self.origin, self.axis_u, self.axis_v, self.normal))
        qx, qy, qz = px - o[0], py - o[1], pz - o[2]
        u = qx * a[0] + qy * a[1] + qz * a[2]
        v = qx * b[0] + qy * b[1] + qz * b[2]
        return u, v, n[0], n[1], n[2]  # a constant normal: scalars

    def to_world(self, uv: np.ndarray) -> np.ndarray:
        uv = np.atleast_2d(uv)
        return self.origin + uv[:, :1] * self.axis_u + uv[:, 1:2] * self.axis_v


@dataclass
class CylinderSide(Part):
    base: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    radius: float = 1.0

    def surface(self, px, py, pz):
        r, c = self.frame.tolist(), self.base.tolist()
        qx, qy, qz = px - c[0], py - c[1], pz - c[2]
        lx = qx * r[0][0] + qy * r[1][0] + qz * r[2][0]
        ly = qx * r[0][1] + qy * r[1][1] + qz * r[2][1]
        lz = qx * r[0][2] + qy * r[1][2] + qz * r[2][2]
        u = np.mod(np.arctan2(ly, lx), 2 * np.pi) * self.radius
        inv = 1.0 / np.maximum(np.hypot(lx, ly), 1e-9)
        nlx, nly = lx * inv, ly * inv
        nx = nlx * r[0][0] + nly * r[0][1]
        ny = nlx * r[1][0] + nly * r[1][1]
        nz = nlx * r[2][0] + nly * r[2][1]
        return u, lz, nx, ny, nz


@dataclass
class EllipsoidPart(Part):
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    radii: np.ndarray = field(default_factory=lambda: np.ones(3))

    def surface(self, px, py, pz):
        r, c, s = self.frame.tolist(), self.centre.tolist(), self.radii.tolist()
        qx, qy, qz = px - c[0], py - c[1], pz - c[2]
        local = [qx * r[0][k] + qy * r[1][k] + qz * r[2][k] for k in range(3)]
        grad = [local[k] / s[k] ** 2 for k in range(3)]
        nx = grad[0] * r[0][0] + grad[1] * r[0][1] + grad[2] * r[0][2]
        ny = grad[0] * r[1][0] + grad[1] * r[1][1] + grad[2] * r[1][2]
        nz = grad[0] * r[2][0] + grad[1] * r[2][1] + grad[2] * r[2][2]
        inv = 1.0 / np.maximum(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-9)
        mean_r = sum(s) / 3
        u = np.mod(np.arctan2(local[1] / s[1], local[0] / s[0]), 2 * np.pi) * mean_r
        v = np.arccos(np.clip(local[2] / s[2], -1.0, 1.0)) * mean_r
        return u, v, nx * inv, ny * inv, nz * inv


# ----------------------------------------------------------------------------- primitives


class Primitive:
    """A shape made of parts; ``intersect`` gives the ray distance and the part hit."""

    name: str
    parts: list[Part]

    _corners: np.ndarray | None = None

    def corners(self) -> np.ndarray | None:
        """8 world corners of a box bounding the primitive (None: test every pixel)."""
        if self._corners is None:
            self._corners = self.bounding_corners()
        return self._corners

    def bounding_corners(self) -> np.ndarray | None:
        return None

    def intersect(self, o: np.ndarray, dx, dy, dz, inv=None) -> tuple[np.ndarray, np.ndarray]:
        """(t, local part index) for unit ray directions; t = inf where missed.

        ``inv`` optionally holds the reciprocals of (dx, dy, dz), shared by all primitives.
        """
        raise NotImplementedError


def box_corners(centre: np.ndarray, frame: np.ndarray, half: np.ndarray) -> np.ndarray:
    """The 8 corners of the box of half sizes ``half`` along the columns of ``frame``."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return centre + (signs * half) @ frame.T


def _to_local(frame: np.ndarray, o: np.ndarray, centre: np.ndarray, dx, dy, dz):
    """Ray origin and directions in a local frame (columns of ``frame`` = local axes)."""
    ol = (frame.T @ (np.asarray(o) - centre)).tolist()  # python floats keep arrays float32
    if frame is IDENTITY:
        return ol, dx, dy, dz
    r = frame.tolist()
    lx = dx * r[0][0] + dy * r[1][0] + dz * r[2][0]
    ly = dx * r[0][1] + dy * r[1][1] + dz * r[2][1]
    lz = dx * r[0][2] + dy * r[1][2] + dz * r[2][2]
    return ol, lx, ly, lz


def _ppm(own: float | None, inherited: float | None) -> float:
    """Texels per metre of a part: its own, else its object's, else 0 (the scene's)."""
    return own if own is not None else inherited if inherited is not None else 0.0


def _face_part(name, key, spec, face: Face, origin, u_vec, v_vec) -> PlanarPart:
    """A planar part of object ``spec``: ``face`` its own settings (texture and texel
    density default to the object's)."""
    texture = spec.texture if face.texture is None else face.texture
    if texture is None:
        raise SceneError(
            f"object {name!r}: face {key!r} has no texture (set 'texture' or faces.{key})"
        )
    su, sv = float(np.linalg.norm(u_vec)), float(np.linalg.norm(v_vec))
    return PlanarPart(
        name=f"{name}.{key}",
        texture=texture,
        size_m=(su, sv),
        emission=face.emission,
        caustics=face.caustics,
        ppm=_ppm(face.texels_per_metre, spec.texels_per_metre),
        origin=np.asarray(origin, float),
        axis_u=np.asarray(u_vec, float) / su,
        axis_v=np.asarray(v_vec, float) / sv,
    )


class Room(Primitive):
    """Axis-aligned box seen from inside; part order: x-, x+, y-, y+, floor, ceiling."""

    FACES = ("wall_xneg", "wall_xpos", "wall_yneg", "wall_ypos", "floor", "ceiling")

    def __init__(self, name: str, spec: schema.Room) -> None:
        self.name = name
        lo, hi = finite_vector(spec.min, f"{name}.min"), finite_vector(spec.max, f"{name}.max")
        if np.any(hi <= lo):
            raise SceneError(f"object {name!r}: max must exceed min on every axis")
        self.lo, self.hi = lo, hi
        ext = hi - lo
        x, y, z = np.eye(3)
        # Inward normals (u x v points into the room): the textures read from inside.
        geometry = {
            "wall_xneg": ([lo[0], lo[1], lo[2]], y * ext[1], z * ext[2]),
            "wall_xpos": ([hi[0], hi[1], lo[2]], -y * ext[1], z * ext[2]),
            "wall_yneg": ([hi[0], lo[1], lo[2]], -x * ext[0], z * ext[2]),
            "wall_ypos": ([lo[0], hi[1], lo[2]], x * ext[0], z * ext[2]),
            "floor": ([lo[0], lo[1], lo[2]], x * ext[0], y * ext[1]),
            "ceiling": ([lo[0], hi[1], hi[2]], x * ext[0], -y * ext[1]),
        }
        self.parts = [
            _face_part(name, key, spec, getattr(spec.faces, key), *geometry[key])
            for key in self.FACES
        ]

    def intersect(self, o, dx, dy, dz, inv=None):
        if np.any(o <= self.lo) or np.any(o >= self.hi):
            raise SceneError(f"camera at {np.round(o, 3).tolist()} is outside room {self.name!r}")
        lo, hi, o = self.lo.tolist(), self.hi.tolist(), np.asarray(o).tolist()
        if inv is None:
            with np.errstate(divide="ignore"):
                inv = (1.0 / dx, 1.0 / dy, 1.0 / dz)
        with np.errstate(invalid="ignore"):
            # From inside, the exit face is the one with positive distance.
            ts = [np.maximum((hi[k] - o[k]) * inv[k], (lo[k] - o[k]) * inv[k]) for k in range(3)]
        tx, ty, tz = ts
        t = np.minimum(np.minimum(tx, ty), tz)
        on_x = (tx <= ty) & (tx <= tz)
        on_y = ~on_x & (ty <= tz)
        # int16 throughout: mixing bools and Python ints would build int64 planes.
        part = np.where(on_x, _I16[0], np.where(on_y, _I16[2], _I16[4]))
        part += np.where(on_x, dx > 0, np.where(on_y, dy > 0, dz > 0))
        return t, part


class Box(Primitive):
    """Solid box seen from outside; part order: x-, x+, y-, y+, z-, z+."""

    FACES = ("xneg", "xpos", "yneg", "ypos", "zneg", "zpos")

    def __init__(self, name: str, spec: schema.Box) -> None:
        self.name = name
        self.centre = finite_vector(spec.centre, f"{name}.centre")
        size = finite_vector(spec.size, f"{name}.size")
        if np.any(size <= 0):
            raise SceneError(f"object {name!r}: size must be positive")
        self.half = size / 2
        self.frame = _yaw_matrix(spec.yaw_deg)
        hx, hy, hz = self.half
        x, y, z = np.eye(3)
        # Outward normals, local frame: (corner, u edge, v edge).
        local = {
            "xneg": ([-hx, hy, -hz], -y * 2 * hy, z * 2 * hz),
            "xpos": ([hx, -hy, -hz], y * 2 * hy, z * 2 * hz),
            "yneg": ([-hx, -hy, -hz], x * 2 * hx, z * 2 * hz),
            "ypos": ([hx, hy, -hz], -x * 2 * hx, z * 2 * hz),
            "zneg": ([-hx, hy, -hz], x * 2 * hx, -y * 2 * hy),
            "zpos": ([-hx, -hy, hz], x * 2 * hx, y * 2 * hy),
        }
        r, c = self.frame, self.centre
        self.parts = [
            _face_part(
                name,
                key,
                spec,
                getattr(spec.faces, key),
                c + r @ np.asarray(local[key][0]),
                r @ local[key][1],
                r @ local[key][2],
            )
            for key in self.FACES
        ]

    def bounding_corners(self):
        return box_corners(self.centre, self.frame, self.half)

    def intersect(self, o, dx, dy, dz, inv=None):
        ol, lx, ly, lz = _to_local(self.frame, o, self.centre, dx, dy, dz)
        near = far = part = None
        half = self.half.tolist()
        if inv is None or lx is not dx:  # reciprocals of the world rays fit an unrotated box
            with np.errstate(divide="ignore"):
                inv = (1.0 / lx, 1.0 / ly, 1.0 / lz)
        with np.errstate(invalid="ignore"):
            for k, d in enumerate((lx, ly, lz)):
                t1 = (-half[k] - ol[k]) * inv[k]
                t2 = (half[k] - ol[k]) * inv[k]
                tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
                # Moving towards -k the ray enters through the + face (part 2k + 1).
                if near is None:
                    near, far, part = tn, tf, (d < 0).astype(np.int16)
                else:  # in place, int16: ``2 * k + bool`` would build an int64 plane
                    better = tn > near
                    np.copyto(part, _I16[2 * k] + (d < 0), where=better)
                    np.maximum(near, tn, out=near)
                    np.minimum(far, tf, out=far)
        hit = (near <= far) & (near > EPS_T)
        return np.where(hit, near, np.inf), part


class Rect(Primitive):
    def __init__(self, name: str, spec: schema.Rect) -> None:
        self.name = name
        origin = finite_vector(spec.origin, f"{name}.origin")
        u_vec, v_vec = finite_vector(spec.u, f"{name}.u"), finite_vector(spec.v, f"{name}.v")
        if abs(np.dot(u_vec, v_vec)) > 1e-6 * np.linalg.norm(u_vec) * np.linalg.norm(v_vec):
            raise SceneError(f"object {name!r}: edge vectors u and v must be perpendicular")
        face = Face(None, spec.emission, spec.caustics, None)
        part = _face_part(name, "face", spec, face, origin, u_vec, v_vec)
        part.name = name
        self.parts = [part]

    def bounding_corners(self):
        p = self.parts[0]
        su, sv = p.size_m
        quad = p.to_world(np.array([[0, 0], [su, 0], [0, sv], [su, sv]], float))
        n = p.normal * 1e-3
        return np.concatenate([quad - n, quad + n])

    def intersect(self, o, dx, dy, dz, inv=None):
        p = self.parts[0]
        n, au, av = p.normal.tolist(), p.axis_u.tolist(), p.axis_v.tolist()
        rel = (np.asarray(o) - p.origin).tolist()  # camera relative to the rectangle's corner
        # Rays parallel to the plane: t = inf, and inf * 0 = nan below (a miss either way).
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = dx * n[0] + dy * n[1] + dz * n[2]
            t = -(rel[0] * n[0] + rel[1] * n[1] + rel[2] * n[2]) / denom
            qx, qy, qz = rel[0] + t * dx, rel[1] + t * dy, rel[2] + t * dz
            a = qx * au[0] + qy * au[1] + qz * au[2]
            b = qx * av[0] + qy * av[1] + qz * av[2]
        hit = (t > EPS_T) & (a >= 0) & (a <= p.size_m[0]) & (b >= 0) & (b <= p.size_m[1])
        return np.where(hit, t, np.inf), np.zeros(t.shape, np.int16)


class Cylinder(Primitive):
    """Finite cylinder seen from outside; parts: side, bottom cap, top cap."""

    def __init__(self, name: str, spec: schema.Cylinder) -> None:
        self.name = name
        self.base = finite_vector(spec.base, f"{name}.base")
        axis = finite_vector(spec.axis, f"{name}.axis")
        if np.linalg.norm(axis) < 1e-9:
            raise SceneError(f"object {name!r}: axis must be non-zero")
        self.frame = _frame_from_axis(axis)
        self.radius = _positive(spec.radius, f"{name}.radius")
        self.height = _positive(spec.height, f"{name}.height")
        self.caps = spec.caps
        side, caps = spec.faces.side, spec.faces.caps
        texture = spec.texture if side is None else side.texture
        if texture is None:
            raise SceneError(f"object {name!r}: no texture")
        ppm = _ppm(None, spec.texels_per_metre)
        self.parts: list[Part] = [
            CylinderSide(
                name=f"{name}.side",
                texture=texture,
                size_m=(2 * np.pi * self.radius, self.height),
                wrap_u=True,
                ppm=ppm,
                base=self.base,
                frame=self.frame,
                radius=self.radius,
            )
        ]
        e1, e2, a = self.frame.T
        r = self.radius
        top = self.base + a * self.height
        # Caps neither emit nor take caustics; their texture is the side's unless set.
        cap = Face(texture if caps is None else caps.texture, 0.0, False, None)
        bottom = (self.base - r * e1 + r * e2, e1 * 2 * r, -e2 * 2 * r)
        self.parts.append(_face_part(name, "bottom", spec, cap, *bottom))
        self.parts.append(
            _face_part(name, "top", spec, cap, top - r * e1 - r * e2, e1 * 2 * r, e2 * 2 * r)
        )

    def bounding_corners(self):
        centre = self.base + self.frame[:, 2] * self.height / 2
        return box_corners(
            centre, self.frame, np.array([self.radius, self.radius, self.height / 2])
        )

    def intersect(self, o, dx, dy, dz, inv=None):
        ol, lx, ly, lz = _to_local(self.frame, o, self.base, dx, dy, dz)
        r2 = self.radius**2
        a = lx * lx + ly * ly
        b = ol[0] * lx + ol[1] * ly
        c = ol[0] ** 2 + ol[1] ** 2 - r2
        t = np.full(np.shape(lx), np.inf, np.float32)
        part = np.zeros(np.shape(lx), np.int16)
        with np.errstate(divide="ignore", invalid="ignore"):
            if c > 0:  # camera outside the infinite cylinder: the near root is the side
                disc = b * b - a * c
                ts = (-b - np.sqrt(np.maximum(disc, 0))) / a
                z = ol[2] + ts * lz
                ok = (disc >= 0) & (ts > EPS_T) & (z >= 0) & (z <= self.height)
                t = np.where(ok, ts, t)
            if self.caps:
                # A cap faces away from its cylinder: only the one on the camera's side shows.
                for k, plane in ((1, 0.0), (2, self.height)):
                    if (k == 1 and ol[2] >= 0.0) or (k == 2 and ol[2] <= self.height):
                        continue
                    tc = (plane - ol[2]) / lz
                    x, y = ol[0] + tc * lx, ol[1] + tc * ly
                    ok = (tc > EPS_T) & (x * x + y * y <= r2) & (tc < t)
                    t = np.where(ok, tc, t)
                    part = np.where(ok, k, part).astype(np.int16)
        return t, part


class Ellipsoid(Primitive):
    def __init__(self, name: str, spec: schema.Ellipsoid) -> None:
        self.name = name
        self.centre = finite_vector(spec.centre, f"{name}.centre")
        self.radii = finite_vector(spec.radii, f"{name}.radii")
        if np.any(self.radii <= 0):
            raise SceneError(f"object {name!r}: radii must be positive")
        self.frame = _yaw_matrix(spec.yaw_deg)
        texture = spec.texture
        mean_r = float(np.mean(self.radii))
        self.parts = [
            EllipsoidPart(
                name=name,
                texture=texture,
                size_m=(2 * np.pi * mean_r, np.pi * mean_r),
                wrap_u=True,
                caustics=spec.caustics,
                ppm=_ppm(None, spec.texels_per_metre),
                centre=self.centre,
                frame=self.frame,
                radii=self.radii,
            )
        ]

    def bounding_corners(self):
        return box_corners(self.centre, self.frame, self.radii)

    def intersect(self, o, dx, dy, dz, inv=None):
        ol, lx, ly, lz = _to_local(self.frame, o, self.centre, dx, dy, dz)
        s = self.radii.tolist()
        ox, oy, oz = (ol[k] / s[k] for k in range(3))
        sx, sy, sz = lx / s[0], ly / s[1], lz / s[2]
        a = sx * sx + sy * sy + sz * sz
        b = ox * sx + oy * sy + oz * sz
        c = ox * ox + oy * oy + oz * oz - 1.0
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(np.maximum(disc, 0))) / a
        ok = (disc >= 0) & (t > EPS_T) & (c > 0)
        return np.where(ok, t, np.inf), np.zeros(np.shape(t), np.int16)


PRIMITIVES: dict[str, type[Primitive]] = {
    "room": Room,
    "box": Box,
    "rect": Rect,
    "cylinder": Cylinder,
    "ellipsoid": Ellipsoid,
}  # + "mesh" (uwpose.synth.mesh), added by build_scene


# ----------------------------------------------------------------------------- scene


@dataclass(frozen=True)
class Marker:
    """An ArUco marker painted on a planar part: corners TL, TR, BR, BL in world (m)."""

    id: int
    part: str
    size: float
    corners: np.ndarray  # (4, 3)


@dataclass
class Scene:
    name: str
    world_frame: str  # description of the world frame
    world_name: str  # its name (frame_id of poses), e.g. "tank"
    primitives: list[Primitive]
    parts: list[Part]
    markers: list[Marker]
    lighting: LightingSpec
    textures: list[np.ndarray]  # one albedo image per part (index = part.index)
    texels_per_metre: float

    def part(self, name: str) -> Part:
        for p in self.parts:
            if p.name == name:
                return p
        raise SceneError(
            f"scene {self.name!r}: no surface named {name!r}; known: {[p.name for p in self.parts]}"
        )


def build_scene(spec: SceneSpec, rng: np.random.Generator, base_dir: Path | None = None) -> Scene:
    """Primitives from the checked scene config, textures painted with ``rng``, markers
    placed. ``base_dir``: the folder relative mesh ``file`` paths start from (the scene
    file's)."""
    from uwpose.synth.mesh import Mesh  # imports this module: registered on first use

    PRIMITIVES.setdefault("mesh", Mesh)
    name = spec.name
    ppm_default = _positive(spec.texels_per_metre, f"{name}.texels_per_metre")
    primitives: list[Primitive] = []
    for obj in spec.objects:
        if obj.type == "mesh" and base_dir is not None:
            obj = replace(obj, file=str(Path(base_dir) / Path(obj.file).expanduser()))
        primitives.append(PRIMITIVES[obj.type](obj.name, obj))
    if not primitives:
        raise SceneError(f"scene {name!r}: no objects")
    parts = [p for prim in primitives for p in prim.parts]
    if len(parts) > np.iinfo(np.int16).max:
        raise SceneError(f"scene {name!r}: too many surfaces")
    images = []
    for index, part in enumerate(parts):
        part.index = index
        part.ppm = part.ppm or ppm_default
        images.append(
            tex.make_texture(part.texture, part.size_m, part.ppm, rng, part.name, part.wrap_u)
        )
    markers = [_place_marker(m, parts, images, name, i) for i, m in enumerate(spec.markers)]
    return Scene(
        name=name,
        world_frame=spec.world_frame,
        world_name=spec.world_frame_name,
        primitives=primitives,
        parts=parts,
        markers=markers,
        lighting=spec.lighting,
        textures=images,
        texels_per_metre=ppm_default,
    )


def _place_marker(
    spec: MarkerSpec, parts: list[Part], images: list[np.ndarray], scene: str, i: int
) -> Marker:
    where = f"scene {scene!r}: markers[{i}]"
    target = [p for p in parts if p.name == spec.surface]
    if not target or not isinstance(target[0], PlanarPart):
        raise SceneError(f"{where}: 'surface' must name a planar surface, got {spec.surface!r}")
    part = target[0]
    size = _positive(spec.size, f"{where}.size")
    cu, cv = finite_vector(spec.centre, f"{where}.centre", 2)
    marker_id = spec.id
    try:
        tex.paint_marker(images[part.index], part.ppm, (cu, cv), size, marker_id)
    except tex.TextureError as exc:
        raise SceneError(f"{where}: {exc}") from None
    h = size / 2
    uv = np.array([[cu - h, cv + h], [cu + h, cv + h], [cu + h, cv - h], [cu - h, cv - h]])
    return Marker(marker_id, part.name, size, part.to_world(uv))
