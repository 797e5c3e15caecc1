"""Triangle meshes as scene objects: a user's own structure from a Wavefront OBJ file.

A scene object ``type: mesh`` (``conf/scenes/*.yaml``)::

    - name: valve
      type: mesh
      file: meshes/valve.obj     # relative to the scene file's folder, or absolute
      position: [0.3, -0.2, 0.0] # where the mesh's origin goes (world, m)
      rotation_deg: [0, 0, 30]   # about world x, y, z, applied in that order (optional)
      scale: 0.01                # mesh units -> metres: a number or [sx, sy, sz]
      texture: {...}             # a procedural texture (uwpose.synth.textures)

The OBJ reader takes ``v x y z`` and ``f a b c ...`` lines (``a/t/n`` forms, negative
indices, polygons split into fans) and ignores the rest (normals, texture
coordinates, groups, materials). Faces are shaded flat (one normal per face, two
sided) and textured by box mapping: each face samples the texture in the plane of
its dominant local axis, in metres, so one procedural texture spec covers the mesh.

Ray casting is vectorised over (triangle, pixel) candidate pairs: each triangle is
tested only on the pixels of its own projected bounding rectangle (Moller-Trumbore),
so the cost follows the mesh's screen area, not triangles x pixels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from uwpose.synth.scene import EPS_T, Part, Primitive, SceneError, box_corners, finite_vector
from uwpose.synth.schema import MeshSpec

NEAR_Z = 0.02  # triangles with a vertex closer than this to the camera plane: no culling
MAX_PAIRS = 2_000_000  # candidate (triangle, pixel) pairs per vectorised batch


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and triangles (T, 3) int64 of an OBJ file.

    Errors name the file and line: ``SceneError("mesh.obj:12: ...")``.
    """
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: cannot read mesh ({exc})") from None
    vertices: list[list[float]] = []
    faces: list[tuple[int, int, int]] = []
    for number, line in enumerate(lines, start=1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        where = f"{path}:{number}"
        if words[0] == "v":
            vertices.append(_vertex(words, where))
        elif words[0] == "f":
            corners = [_index(w, len(vertices), where) for w in words[1:]]
            if len(corners) < 3:
                raise SceneError(f"{where}: a face needs at least 3 vertices, got {len(corners)}")
            faces.extend(
                (corners[0], corners[k], corners[k + 1]) for k in range(1, len(corners) - 1)
            )
    if not faces:
        raise SceneError(f"{path}: no faces ('f' lines) in the mesh")
    return np.asarray(vertices, np.float64), np.asarray(faces, np.int64)


def _vertex(words: list[str], where: str) -> list[float]:
    try:
        xyz = [float(w) for w in words[1:4]]
    except ValueError:
        xyz = []
    if len(xyz) != 3 or not np.all(np.isfinite(xyz)):
        raise SceneError(
            f"{where}: expected 'v x y z' with 3 finite numbers, got {' '.join(words)!r}"
        )
    return xyz


def _index(word: str, count: int, where: str) -> int:
    """0-based vertex index of one face corner ('7', '7/1', '7//3', '-1')."""
    try:
        k = int(word.split("/", 1)[0])
    except ValueError:
        raise SceneError(f"{where}: face corner {word!r} is not a vertex index") from None
    index = k - 1 if k > 0 else count + k  # OBJ counts from 1; negative: from the last one
    if k == 0 or index < 0 or index >= count:
        raise SceneError(
            f"{where}: face refers to vertex {word!r}, but {count} vertices are defined so far"
        )
    return index


@dataclass
class MeshPart(Part):
    """The surface of a mesh: flat per-face normals, box-mapped (u, v) in metres."""

    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  # local texture origin
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))  # columns: local axes
    normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (T, 3) world
    dominant: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (T,) 0..2
    uses_faces = True  # surface() needs the face hit at each point

    def surface(self, px, py, pz, face=None):
        if face is None:
            raise SceneError(f"mesh part {self.name!r}: surface() needs the face of every point")
        r, o = self.frame.tolist(), self.origin.tolist()
        qx, qy, qz = px - o[0], py - o[1], pz - o[2]
        local = [qx * r[0][k] + qy * r[1][k] + qz * r[2][k] for k in range(3)]
        axis = self.dominant[face]
        # The texture plane of a face: the two local axes after its dominant one.
        u = np.where(axis == 0, local[1], np.where(axis == 1, local[2], local[0]))
        v = np.where(axis == 0, local[2], np.where(axis == 1, local[0], local[1]))
        n = self.normals[face].astype(np.float32)
        return u, v, n[:, 0], n[:, 1], n[:, 2]


class Mesh(Primitive):
    """A triangle mesh from an OBJ file, placed by position, rotation and scale."""

    has_faces = True  # intersect() also returns the face hit at every pixel

    def __init__(self, name: str, spec: MeshSpec) -> None:
        self.name = name
        if not spec.file:
            raise SceneError(f"object {name!r}: 'file' (an OBJ mesh) is required")
        vertices, self.triangles = read_obj(Path(spec.file))
        scale = spec.scale
        scale = finite_vector([scale] * 3 if isinstance(scale, float) else scale, f"{name}.scale")
        if np.any(scale <= 0):
            raise SceneError(f"object {name!r}: scale must be positive, got {spec.scale!r}")
        angles = finite_vector(spec.rotation_deg, f"{name}.rotation_deg")
        self.frame = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
        self.position = finite_vector(spec.position, f"{name}.position")
        local = vertices * scale
        self.vertices = self.position + local @ self.frame.T  # world (V, 3)
        a, b, c = (self.vertices[self.triangles[:, k]] for k in range(3))
        self.e1, self.e2, self.v0 = b - a, c - a, a
        cross = np.cross(self.e1, self.e2)
        norm = np.linalg.norm(cross, axis=1)
        if np.any(norm <= 0):
            bad = int(np.flatnonzero(norm <= 0)[0])
            raise SceneError(f"{spec.file}: face {bad + 1} is degenerate (zero area)")
        normals = cross / norm[:, None]
        # Closed and consistently wound: seen from outside, back faces are never the
        # nearest hit and can be skipped; ``outward`` = +1 if the winding faces out.
        self.outward = _closed_orientation(self.triangles, self.vertices)
        self.lo, self.hi = local.min(axis=0), local.max(axis=0)
        extent = float(np.max(self.hi - self.lo))
        self.parts = [
            MeshPart(
                name=name,
                texture=spec.texture,
                size_m=(extent, extent),
                ppm=spec.texels_per_metre or 0.0,
                caustics=spec.caustics,
                origin=self.position + self.frame @ self.lo,
                frame=self.frame,
                normals=normals,
                dominant=np.argmax(np.abs(normals @ self.frame), axis=1),
            )
        ]

    def bounding_corners(self):
        half = (self.hi - self.lo) / 2 + 1e-6
        centre = self.position + self.frame @ ((self.hi + self.lo) / 2)
        return box_corners(centre, self.frame, half)

    def intersect(self, o, dx, dy, dz, inv=None, project: Callable | None = None):
        """(t, part 0, face index or -1); ``project`` maps world points to (u, v, z) in the
        pixel grid of these rays; without it every triangle meets every ray (slow)."""
        shape = np.shape(dx)
        h, w = shape
        t = np.full(h * w, np.inf, np.float32)
        face = np.full(h * w, -1, np.int32)
        self._origin = np.asarray(o, np.float64)
        tri, x0, y0, tw, th = self._candidates(project, w, h)
        if len(tri):
            rays = [np.ravel(d) for d in (dx, dy, dz)]
            for chunk in _batches(tw * th, MAX_PAIRS):
                self._test_pairs(o, rays, tri[chunk], x0[chunk], y0[chunk], tw[chunk], th[chunk],
                                 w, t, face)  # fmt: skip
        return t.reshape(shape), np.zeros(shape, np.int16), face.reshape(shape)

    def _inside_bounds(self, point: np.ndarray) -> bool:
        local = (point - self.position) @ self.frame
        return bool(np.all(local >= self.lo - 1e-9) and np.all(local <= self.hi + 1e-9))

    def _candidates(self, project: Callable | None, w: int, h: int):
        """Per triangle the pixel rectangle it can cover: (triangles, x0, y0, width, height)."""
        n = len(self.triangles)
        if project is None:
            full = np.ones(n, np.int64)
            return np.arange(n), 0 * full, 0 * full, full * w, full * h
        u, v, z = project(self.vertices)
        tu, tv, tz = (a[self.triangles] for a in (u, v, z))  # (T, 3)
        behind = np.all(tz <= 0, axis=1)
        straddles = np.any(tz <= NEAR_Z, axis=1)  # projection unreliable: whole grid
        with np.errstate(invalid="ignore"):
            x0 = np.where(straddles, 0, np.floor(tu.min(axis=1)))
            x1 = np.where(straddles, w, np.ceil(tu.max(axis=1)) + 1)
            y0 = np.where(straddles, 0, np.floor(tv.min(axis=1)))
            y1 = np.where(straddles, h, np.ceil(tv.max(axis=1)) + 1)
        x0, y0 = np.clip(x0, 0, w).astype(np.int64), np.clip(y0, 0, h).astype(np.int64)
        x1, y1 = np.clip(x1, 0, w).astype(np.int64), np.clip(y1, 0, h).astype(np.int64)
        keep = ~behind & (x1 > x0) & (y1 > y0)
        if self.outward and not self._inside_bounds(self._origin):
            facing = np.einsum("ij,ij->i", np.cross(self.e1, self.e2), self._origin - self.v0)
            keep &= facing * self.outward > 0
        tri = np.flatnonzero(keep)
        return tri, x0[keep], y0[keep], (x1 - x0)[keep], (y1 - y0)[keep]

    def _test_pairs(self, o, rays, tri, x0, y0, tw, th, width, t, face) -> None:
        """Moller-Trumbore on every (triangle, pixel of its rectangle) pair; z-buffer into t.

        With the ray origin fixed, every triple product of the test is d . (a vector of
        the triangle): det = d.(e2 x e1), u det = d.(e2 x s), v det = d.(s x e1), with
        s = o - v0; so a pair costs three dot products (``_ray_terms``)."""
        areas = tw * th
        pair_tri = np.repeat(np.arange(len(tri)), areas)
        k = np.arange(int(areas.sum())) - np.repeat(np.cumsum(areas) - areas, areas)
        tw_p = tw[pair_tri]
        pix = (y0[pair_tri] + k // tw_p) * width + x0[pair_tri] + k % tw_p
        tri_id = tri[pair_tri]
        terms, numerator = self._ray_terms(o)
        d = np.stack([r[pix] for r in rays], axis=1).astype(np.float64)
        det, u, v = np.einsum("pk,pjk->jp", d, terms[tri_id])
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_det = 1.0 / det
            u, v = u * inv_det, v * inv_det
            dist = numerator[tri_id] * inv_det
        hit = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (dist > EPS_T)
        pix, dist, tri_id = pix[hit], dist[hit].astype(np.float32), tri_id[hit]
        np.minimum.at(t, pix, dist)
        nearest = dist <= t[pix]  # the winner of each pixel (ties: any of them)
        face[pix[nearest]] = tri_id[nearest]

    def _ray_terms(self, o) -> tuple[np.ndarray, np.ndarray]:
        """Per triangle (T, 3, 3): rows e2 x e1, e2 x s, s x e1; and (T,) e2 . (s x e1)."""
        s = np.asarray(o, np.float64) - self.v0
        q = np.cross(s, self.e1)
        terms = np.stack([np.cross(self.e2, self.e1), np.cross(self.e2, s), q], axis=1)
        return terms, np.einsum("ij,ij->i", self.e2, q)


def _closed_orientation(triangles: np.ndarray, vertices: np.ndarray) -> int:
    """+1 / -1 if the mesh is closed and consistently wound with faces pointing out / in
    (every directed edge once, its reverse once); 0 if open or inconsistent."""
    n = len(vertices)
    heads = triangles.ravel()
    tails = np.roll(triangles, -1, axis=1).ravel()
    edges = heads * n + tails
    if len(np.unique(edges)) != len(edges) or not np.all(np.isin(tails * n + heads, edges)):
        return 0
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    volume = np.einsum("ij,ij->", a, np.cross(b, c))  # 6 x the signed volume
    return 1 if volume > 0 else -1 if volume < 0 else 0


def _batches(sizes: np.ndarray, limit: int) -> list[slice]:
    """Consecutive slices of ``sizes`` whose sums stay near ``limit`` (at least one item)."""
    out, start, total = [], 0, 0
    for i, s in enumerate(sizes.tolist()):
        if total and total + s > limit:
            out.append(slice(start, i))
            start, total = i, 0
        total += s
    out.append(slice(start, len(sizes)))
    return out
