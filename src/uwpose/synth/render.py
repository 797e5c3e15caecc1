"""The renderer: analytic ray casting, lamp and ambient lighting, water, sensor.

Why a ray caster in numpy rather than a rasteriser (pyrender/EGL): it runs headless
on any CPU with nothing but numpy and OpenCV, is bit-for-bit deterministic, gives the
exact range along every ray (which the water model needs per pixel), and the scenes
here are a few dozen analytic primitives (and optional triangle meshes,
``uwpose.synth.mesh``), so per-pixel cost stays a few dozen vectorised array
operations. Each primitive is tested only inside the image rectangle its bounding
box projects to (all boxes projected in one step).

Per camera and frame: world rays -> nearest hit (distance, part) -> per-part texture
coordinates -> one ``cv2.remap`` into the texture atlas -> normals, lamps and ambient
light on a coarse grid -> water (``uwpose.synth.water``: attenuation and veiling light
per pixel; forward scatter and lamp backscatter, smooth halos, on the coarse grid;
suspended particles) -> sensor (exposure and gain, Poisson-Gaussian noise, 16-bit
ADC, a tone curve with a highlight shoulder and gamma, 8 bits).

Speed (640 x 480, one core): mostly memory traffic, so work stays on contiguous
float32 planes, smooth terms on the coarse grid, and exp through ``cv2.exp`` (whose
argument is floored: it is 60x slower on values that underflow).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from uwpose.synth import textures as tex
from uwpose.synth import water as wat
from uwpose.synth.camera import StereoRig
from uwpose.synth.scene import PlanarPart, Scene
from uwpose.synth.schema import LightingSpec

PARTICLE_ALBEDO = 1.0  # particles scatter strongly forward: bright when lit from behind
FAR = 1.0e3  # range given to rays that hit nothing (m): exp(-c * FAR) == 0
NEAR = 0.02  # bounding boxes closer than this to the camera plane are not culled


@dataclass(frozen=True)
class Lighting:
    ambient_colour: np.ndarray  # (3,) colour of the light from above
    ambient_irradiance: float  # irradiance just under the water surface
    ambient_from_above: float  # 0: uniform ambient; 1: all from above (Lambert on n_z)
    surface_z: float  # world height of the water surface (ambient depth attenuation)
    veil_gain: float  # veiling light B_inf = veil_gain * (b / c) * ambient at the camera
    lamps: tuple[wat.Lamp, ...]
    caustic_strength: float = 0.0
    caustic_period_m: float = 0.3
    caustic_speed_mps: float = 0.05
    emission_colour: np.ndarray = field(default_factory=lambda: np.ones(3))


@dataclass(frozen=True)
class Sensor:
    exposure: float  # linear gain from radiance to the sensor's 0..1 range
    shot_noise: float  # Poisson part: variance = shot_noise * signal
    read_noise: float  # Gaussian part: standard deviation
    gamma: float  # display gamma of the camera's tone curve
    forward_scatter_angle: float  # blur sigma (rad) per (1/m scattering * m range)
    knee: float  # highlights above this roll off smoothly instead of clipping
    gain: float = 1.0  # analogue gain over the reference exposure: amplifies the noise too


def lighting_from_config(
    spec: LightingSpec, lamps: list[wat.Lamp], caustics: float | None
) -> Lighting:
    ambient, caustic = spec.ambient, spec.caustics
    return Lighting(
        ambient_colour=np.asarray(ambient.colour, np.float64),
        ambient_irradiance=ambient.irradiance,
        ambient_from_above=ambient.from_above,
        surface_z=ambient.surface_z,
        veil_gain=ambient.veil_gain,
        lamps=tuple(lamps),
        caustic_strength=float(caustic.strength if caustics is None else caustics),
        caustic_period_m=caustic.period_m,
        caustic_speed_mps=caustic.speed_mps,
        emission_colour=np.asarray(spec.emission_colour, np.float64),
    )


class Renderer:
    """Renders stereo pairs of one scene through one water body with one rig.

    Colour work is planar (three (H, W) float32 arrays): numpy broadcasts over a
    trailing channel axis about five times slower. Terms that vary slowly across the
    image (irradiance, lamp backscatter, forward scatter) are computed every
    ``subsample`` pixels and interpolated back exactly onto the pixel grid.
    """

    def __init__(
        self,
        scene: Scene,
        rig: StereoRig,
        water: wat.Water,
        lighting: Lighting,
        sensor: Sensor,
        filter_range_m: float,
        seed: int,
        subsample: int | None = None,
        table_nodes: int = 16,
        atlas: tuple[np.ndarray, list[tex.AtlasTile]] | None = None,
    ) -> None:
        self.scene, self.rig, self.water = scene, rig, water
        self.lighting, self.sensor = lighting, sensor
        k = rig.intrinsics
        self.shape = (k.height, k.width)
        self.dirs = k.ray_directions()
        self._dc = [np.ascontiguousarray(self.dirs[..., i]) for i in range(3)]
        self.subsample = subsample if subsample is not None else (2 if k.width >= 320 else 1)
        s = self.subsample
        ys, xs = np.mgrid[0 : k.height, 0 : k.width].astype(np.float32)
        self._up = (xs / s, ys / s)  # full pixel -> coarse grid (factors other than 2)
        if atlas is None:
            self._build_atlas(filter_range_m)
        else:  # shared with a renderer of the same scene and focal length
            self.atlas, self.tiles = atlas
        self._build_parts()
        self._rays = None
        self._nodes = wat.range_nodes(_table_range(water), table_nodes)
        coarse_dirs = self.dirs[::s, ::s]
        self._tables = [
            _interleaved_table(
                wat.lamp_backscatter_table(
                    coarse_dirs,
                    list(lighting.lamps),
                    np.array([rig.baseline * right, 0.0, 0.0]),
                    water,
                    self._nodes,
                )
            )
            for right in (0, 1)
        ]
        rng = np.random.default_rng([seed, 0xCA05])
        self._caustic = tex.caustic_pattern(256, rng) if lighting.caustic_strength > 0 else None
        self._noise_bank = rng.standard_normal(4 * k.width * k.height * 3 + 1024, dtype=np.float32)
        self._lut = tone_curve(sensor.gamma, sensor.knee)

    # ------------------------------------------------------------------ set-up

    def _build_atlas(self, filter_range_m: float) -> None:
        fx = self.rig.intrinsics.fx
        images = []
        for part, image in zip(self.scene.parts, self.scene.textures, strict=True):
            # One pixel at the typical range covers range/fx metres: blur to that footprint.
            sigma = 0.5 * part.ppm * filter_range_m / fx
            images.append(tex.prefilter(image, sigma))
        atlas, tiles = tex.pack_atlas(
            images, [p.ppm for p in self.scene.parts], [p.wrap_u for p in self.scene.parts]
        )
        self.atlas, self.tiles = atlas, tiles

    def _build_parts(self) -> None:
        parts = self.scene.parts
        self._part_offset = []
        offset = 0
        for prim in self.scene.primitives:
            self._part_offset.append(offset)
            offset += len(prim.parts)
        # Look-up tables indexed by part id + 1 (0 = no hit).
        corners = [prim.corners() for prim in self.scene.primitives]
        self._bounded = np.array([i for i, c in enumerate(corners) if c is not None], int)
        self._corners = np.array([c for c in corners if c is not None]).reshape(-1, 8, 3)
        # Planar parts have one normal each (table by part id + 1; row 0: no hit).
        self._curved = [p for p in parts if not isinstance(p, PlanarPart)]
        self._any_faces = any(_has_faces(prim) for prim in self.scene.primitives)
        self.faces: np.ndarray | None = None
        self._flat_normals = np.zeros((len(parts) + 1, 3), np.float32)
        for p in parts:
            if isinstance(p, PlanarPart):
                self._flat_normals[p.index + 1] = p.normal
        self._emission = np.array([0.0] + [p.emission for p in parts], np.float32)
        self._caustic_parts = np.array([False] + [p.caustics for p in parts])

    def _upsample(self, planes: list[np.ndarray]) -> list[np.ndarray]:
        """Coarse planes (sampled at every ``subsample``-th pixel) back onto the pixel grid."""
        if self.subsample == 1:
            return planes
        h, w = self.shape
        if self.subsample == 2:  # pyrUp puts coarse sample i on pixel 2i: aligned, and fast
            # Plane by plane: contiguous results, which the per-pixel stages read faster.
            return [cv2.pyrUp(p)[:h, :w] for p in planes]
        mx, my = self._up
        return [
            cv2.remap(p, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for p in planes
        ]

    # ------------------------------------------------------------------ geometry

    def _world_rays(self, r_wc: np.ndarray):
        """World ray directions and their reciprocals; the two cameras of a rectified rig
        share the rotation, so the last result is kept for the second camera."""
        key = r_wc.tobytes()
        if self._rays is not None and self._rays[0] == key:
            return self._rays[1], self._rays[2]
        r = r_wc.tolist()
        cx, cy, cz = self._dc
        dirs = tuple(cx * r[i][0] + cy * r[i][1] + cz * r[i][2] for i in range(3))
        with np.errstate(divide="ignore"):
            inv = tuple(1.0 / d for d in dirs)
        self._rays = (key, dirs, inv)
        return dirs, inv

    def _screen_boxes(self, r_wc: np.ndarray, centre: np.ndarray) -> list[tuple | None]:
        """Per primitive the pixel rectangle (y0, y1, x0, x1) its bounding box can cover,
        None if off screen; all bounding boxes projected in one vectorised step."""
        h, w = self.shape
        boxes: list[tuple | None] = [(0, h, 0, w)] * len(self.scene.primitives)
        if self._bounded.size == 0:
            return boxes
        cam = (self._corners - centre) @ r_wc  # (P, 8, 3): corners in the camera frame
        z = cam[..., 2]
        k = self.rig.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            u = k.fx * cam[..., 0] / z + k.cx
            v = k.fy * cam[..., 1] / z + k.cy
        x0 = np.maximum(np.floor(u.min(axis=1)), 0).astype(int).tolist()
        y0 = np.maximum(np.floor(v.min(axis=1)), 0).astype(int).tolist()
        x1 = np.minimum(np.ceil(u.max(axis=1)) + 1, w).astype(int).tolist()
        y1 = np.minimum(np.ceil(v.max(axis=1)) + 1, h).astype(int).tolist()
        behind = np.all(z <= 0, axis=1).tolist()
        near = np.any(z <= NEAR, axis=1).tolist()  # straddles the camera plane: no culling
        for j, i in enumerate(self._bounded.tolist()):
            if behind[j]:
                boxes[i] = None
            elif not near[j]:
                inside = x0[j] < x1[j] and y0[j] < y1[j]
                boxes[i] = (y0[j], y1[j], x0[j], x1[j]) if inside else None
        return boxes

    def cast(self, r_wc: np.ndarray, centre: np.ndarray):
        """Nearest hit along every pixel ray: (distance, part id or -1, world dirs).

        Primitives with faces (meshes) also record the face hit; the last cast's face map
        is kept in ``self.faces`` (-1 elsewhere) for texturing and shading.
        """
        (dx, dy, dz), inv = self._world_rays(r_wc)
        t = np.full(self.shape, np.inf, np.float32)
        pid = np.full(self.shape, -1, np.int16)
        self.faces = np.full(self.shape, -1, np.int32) if self._any_faces else None
        boxes = self._screen_boxes(r_wc, centre)
        for prim, offset, box in zip(self.scene.primitives, self._part_offset, boxes, strict=True):
            if box is None:
                continue
            y0, y1, x0, x1 = box
            sub = (slice(y0, y1), slice(x0, x1))
            rays = (centre, dx[sub], dy[sub], dz[sub], tuple(i[sub] for i in inv))
            fk = -1  # the face map of primitives without faces
            if _has_faces(prim):
                project = self._projector(r_wc, centre, x0, y0)
                tk, pk, fk = prim.intersect(*rays, project=project)
            else:
                tk, pk = prim.intersect(*rays)
            closer = tk < t[sub]
            np.copyto(t[sub], tk, where=closer)  # faster than boolean-mask assignment
            np.copyto(pid[sub], pk + offset, where=closer)
            if self.faces is not None:
                np.copyto(self.faces[sub], fk, where=closer)
        return t, pid, (dx, dy, dz)

    def _projector(self, r_wc: np.ndarray, centre: np.ndarray, x0: int, y0: int):
        """World points -> (u, v, z): pixel coordinates relative to (x0, y0), camera depth."""
        k = self.rig.intrinsics

        def project(points: np.ndarray):
            cam = (points - centre) @ r_wc
            z = cam[:, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                return k.fx * cam[:, 0] / z + k.cx - x0, k.fy * cam[:, 1] / z + k.cy - y0, z

        return project

    def _surfaces(self, pid: np.ndarray, points: tuple[np.ndarray, ...]):
        """Atlas coordinates of every hit, one vectorised call per part."""
        n = pid.size
        flat = pid.ravel()
        map_x = np.full(n, -16.0, np.float32)  # outside the atlas: remap returns 0 (water)
        map_y = np.full(n, -16.0, np.float32)
        order = np.argsort(flat, kind="stable")
        counts = np.bincount(flat.astype(np.int64) + 1, minlength=len(self.scene.parts) + 1)
        start = counts[0]
        px, py, pz = (p.ravel() for p in points)
        for part, count in zip(self.scene.parts, counts[1:], strict=True):
            if count == 0:
                continue
            idx = order[start : start + count]
            start += count
            faces = (self.faces.ravel()[idx],) if _uses_faces(part) else ()
            u, v = part.surface(px[idx], py[idx], pz[idx], *faces)[:2]
            tile = self.tiles[part.index]
            tu = u * tile.ppm
            tu = np.mod(tu, tile.width) if tile.wrap_u else np.clip(tu, 0.0, tile.width)
            map_x[idx] = tile.x0 + tu - 0.5
            map_y[idx] = tile.y0 + np.clip(v * tile.ppm, 0.0, tile.height) - 0.5
        h, w = self.shape
        return map_x.reshape(h, w), map_y.reshape(h, w)

    def _normals(self, pid: np.ndarray, points, dirs) -> list[np.ndarray]:
        """Unit normals facing the camera (coarse grid: only the lighting needs them).
        Planar parts come from a per-part table; curved parts are evaluated per pixel."""
        index = pid + 1
        normals = [np.take(self._flat_normals[:, k], index) for k in range(3)]
        flat = pid.ravel()
        s = self.subsample
        faces = None if self.faces is None else self.faces[::s, ::s].ravel()
        for part in self._curved:
            idx = np.flatnonzero(flat == part.index)
            if idx.size:
                extra = (faces[idx],) if _uses_faces(part) else ()
                nxyz = part.surface(*(p.ravel()[idx] for p in points), *extra)[2:]
                for k in range(3):
                    normals[k].reshape(-1)[idx] = nxyz[k]
        facing = normals[0] * dirs[0] + normals[1] * dirs[1] + normals[2] * dirs[2]
        flip = np.where(facing > 0, np.float32(-1.0), np.float32(1.0))
        return [n * flip for n in normals]

    # ------------------------------------------------------------------ light

    def _irradiance(
        self, points, dirs, pid, r_wc, centre, right: bool, time_s: float
    ) -> list[np.ndarray]:
        """Ambient + lamp irradiance planes (R, G, B) on the coarse grid."""
        s = self.subsample
        points = [np.ascontiguousarray(p[::s, ::s]) for p in points]
        pid = np.ascontiguousarray(pid[::s, ::s])
        normals = self._normals(pid, points, [d[::s, ::s] for d in dirs])
        light, w = self.lighting, self.water
        above = light.ambient_from_above
        geometry = (1.0 - above) + (0.5 * above) * (1.0 + normals[2])
        if self._caustic is not None:
            geometry = geometry * self._caustics(points, pid, time_s)
        depth = np.maximum(light.surface_z - points[2], 0.0)
        kd = (w.a + 0.3 * w.b).tolist()  # diffuse attenuation of the light from above
        colour = (light.ambient_colour * light.ambient_irradiance).tolist()
        planes = [colour[c] * np.exp(depth * -kd[c]) * geometry for c in range(3)]
        if light.lamps:
            for c, lamp_plane in enumerate(self._lamps(points, normals, r_wc, centre, right)):
                planes[c] += lamp_plane
        return planes

    def _caustics(self, points, pid: np.ndarray, time_s: float) -> np.ndarray:
        light = self.lighting
        size = self._caustic.shape[0]
        px, py = points[0], points[1]
        drift = float(light.caustic_speed_mps * time_s)  # a numpy scalar would upcast the maps
        layers = []
        for scale, (vx, vy) in ((1.0, (1.0, 0.3)), (1.37, (-0.4, 0.9))):
            k = size / (light.caustic_period_m * scale)
            mx = (px + vx * drift) * k
            my = (py + vy * drift) * k
            layers.append(
                cv2.remap(self._caustic, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            )
        pattern = 0.5 * (layers[0] + layers[1])
        mean = float(np.mean(self._caustic))
        factor = 1.0 + light.caustic_strength * (pattern - mean) / max(1.0 - mean, 1e-3)
        return np.where(self._caustic_parts[pid + 1], np.maximum(factor, 0.0), 1.0).astype(
            np.float32
        )

    def _lamps(
        self, points, normals, r_wc: np.ndarray, centre: np.ndarray, right: bool
    ) -> list[np.ndarray]:
        """Jaffe-McGlamery lamp irradiance I0 cos^M(theta) exp(-c R) / R^2 * cos(incidence)."""
        px, py, pz = points
        nx, ny, nz = normals
        c = self.water.c.tolist()
        total = [np.zeros(px.shape, np.float32) for _ in range(3)]
        offset = np.array([self.rig.baseline if right else 0.0, 0.0, 0.0])
        for lamp in self.lighting.lamps:
            pos = (centre + r_wc @ (lamp.position - offset)).tolist()
            axis = (r_wc @ lamp.axis).tolist()
            lx, ly, lz = pos[0] - px, pos[1] - py, pos[2] - pz  # surface -> lamp
            r2 = np.maximum(lx * lx + ly * ly + lz * lz, 1e-4)
            inv = 1.0 / np.sqrt(r2)
            cos_i = np.maximum((nx * lx + ny * ly + nz * lz) * inv, 0.0)
            cos_b = np.maximum((axis[0] * lx + axis[1] * ly + axis[2] * lz) * -inv, 0.0)
            beam = cos_b
            for _ in range(lamp.exponent - 1):
                beam = beam * cos_b
            geo = beam * cos_i / r2
            dist = r2 * inv
            for ch, i0 in enumerate(lamp.intensity.tolist()):
                total[ch] += (i0 * geo) * np.exp(dist * -c[ch])
        return total

    # ------------------------------------------------------------------ image formation

    def radiance(
        self,
        r_wc: np.ndarray,
        centre: np.ndarray,
        time_s: float,
        right: bool,
        particles: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Linear image (H, W, 3) reaching the lens, and the range (H, W) of every pixel.

        ``particles``: world positions (N, 3) and diameters (N,) of suspended particles,
        the same for both cameras of a pair (``uwpose.synth.water.sample_particles``).
        """
        r_wc = np.asarray(r_wc, np.float64)
        centre = np.asarray(centre, np.float64)
        t, pid, (dx, dy, dz) = self.cast(r_wc, centre)
        hit = pid >= 0
        rng_ = np.where(hit, t, np.float32(FAR))
        reach = np.where(hit, t, np.float32(0.0))
        c0 = centre.tolist()
        points = (c0[0] + reach * dx, c0[1] + reach * dy, c0[2] + reach * dz)
        map_x, map_y = self._surfaces(pid, points)
        albedo = _planes(
            cv2.remap(
                self.atlas,
                map_x,
                map_y,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
        )
        irradiance = self._upsample(
            self._irradiance(points, (dx, dy, dz), pid, r_wc, centre, right, time_s)
        )
        signal = [albedo[c] * irradiance[c] for c in range(3)]
        if np.any(self._emission):
            emission = np.take(self._emission, pid + 1)  # take: faster than fancy indexing
            for c, e in enumerate(self.lighting.emission_colour.tolist()):
                signal[c] += emission * e
        image = self._through_water(signal, rng_, centre, right)
        if particles is not None and len(particles[0]):
            self._add_particles(image, particles, r_wc, centre, right, rng_)
        return cv2.merge(image), rng_

    def _add_particles(self, image, particles, r_wc, centre, right: bool, rng_) -> None:
        """Splat lit, attenuated particles in front of the scene into the image planes."""
        k, w, light = self.rig.intrinsics, self.water, self.lighting
        points, diameter = particles
        cam = (points - centre) @ r_wc
        z = np.maximum(cam[:, 2], 1e-6)
        u, v = k.fx * cam[:, 0] / z + k.cx, k.fy * cam[:, 1] / z + k.cy
        h, wd = self.shape
        ok = (cam[:, 2] > 0.03) & (u >= 0) & (u <= wd - 1) & (v >= 0) & (v <= h - 1)
        cam, z, u, v, diameter, world = cam[ok], z[ok], u[ok], v[ok], diameter[ok], points[ok]
        dist = np.linalg.norm(cam, axis=1)
        visible = dist < rng_[np.round(v).astype(int), np.round(u).astype(int)]  # not behind
        cam, z, u, v, diameter, world, dist = (
            a[visible] for a in (cam, z, u, v, diameter, world, dist)
        )
        if not len(z):
            return
        depth = np.maximum(light.surface_z - world[:, 2], 0.0)[:, None]
        irradiance = light.ambient_colour * light.ambient_irradiance * np.exp(-depth * w.G)
        offset = np.array([self.rig.baseline if right else 0.0, 0.0, 0.0])
        for lamp in light.lamps:
            to_particle = cam - (lamp.position - offset)
            r = np.maximum(np.linalg.norm(to_particle, axis=1), 0.02)
            beam = np.clip(to_particle @ lamp.axis / r, 0.0, 1.0) ** lamp.exponent
            irradiance = irradiance + lamp.intensity * (beam / r**2)[:, None] * np.exp(
                -r[:, None] * w.c
            )
        radiance = PARTICLE_ALBEDO * irradiance * np.exp(-dist[:, None] * w.c)
        # A speck smaller than a pixel adds its radiance times the pixel area it covers.
        coverage = np.minimum(np.pi * (k.fx * diameter / (2 * z)) ** 2, 1.0)
        u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = u - u0, v - v0
        u1, v1 = np.minimum(u0 + 1, wd - 1), np.minimum(v0 + 1, h - 1)
        corners = (
            (v0, u0, (1 - fu) * (1 - fv)),
            (v0, u1, fu * (1 - fv)),
            (v1, u0, (1 - fu) * fv),
            (v1, u1, fu * fv),
        )
        for c in range(3):
            value = radiance[:, c] * coverage
            flat = np.zeros(h * wd)
            for vv, uu, weight in corners:
                flat += np.bincount(vv * wd + uu, weights=value * weight, minlength=h * wd)
            image[c] = image[c] + flat.reshape(h, wd).astype(np.float32)

    def _through_water(
        self, signal: list[np.ndarray], rng_: np.ndarray, centre: np.ndarray, right: bool
    ) -> list[np.ndarray]:
        w, light = self.water, self.lighting
        depth = max(light.surface_z - float(centre[2]), 0.0)
        ambient = (
            light.ambient_colour * light.ambient_irradiance * np.exp(-depth * (w.a + 0.3 * w.b))
        )
        veil = (light.veil_gain * w.b / np.maximum(w.c, 1e-6) * ambient).tolist()
        # Forward scatter only where it can show: its weight exp(-G z) - exp(-c z) peaks
        # at z* = ln(c/G) / (c - G); clear water stays below 2 % (and below a pixel of blur).
        z_peak = np.log(w.c / w.G) / np.maximum(w.c - w.G, 1e-9)
        scatter = float(np.max(np.exp(-w.G * z_peak) - np.exp(-w.c * z_peak))) > 0.02
        spread = self.sensor.forward_scatter_angle * float(np.mean(w.b)) * self.rig.intrinsics.fx
        step = self.subsample
        coarse_range = np.ascontiguousarray(rng_[::step, ::step])
        sigma = spread * np.minimum(coarse_range, 50.0)
        scatter = scatter and float(sigma.max()) > 1.0
        # Direct signal and veiling light per channel: cv2.exp on contiguous planes is
        # faster than a gather from a range table (cache misses).
        beta_d, beta_b = w.beta_D.tolist(), w.beta_B.tolist()
        image = []
        for c in range(3):  # in place: each full-size temporary costs a pass over memory
            plane = _decay(rng_, beta_d[c])
            plane *= signal[c]
            veiled = _decay(rng_, beta_b[c])  # veil (1 - exp(-beta_B z)), as -veil e + veil
            veiled *= np.float32(-veil[c])
            veiled += np.float32(veil[c])
            plane += veiled
            image.append(plane)
        # Forward scatter and lamp backscatter are smooth halos: both on the coarse grid,
        # summed there and brought to the pixel grid in one upsampling.
        halo = self._lamp_backscatter(coarse_range, right) if light.lamps else [0.0] * 3
        if scatter:
            g, beam = w.G.tolist(), w.c.tolist()
            for c, plane in enumerate(self._forward_scatter(signal, sigma)):
                weight = np.maximum(_decay(coarse_range, g[c]) - _decay(coarse_range, beam[c]), 0)
                halo[c] = halo[c] + plane * weight
        if scatter or light.lamps:
            for c, plane in enumerate(self._upsample(halo)):
                image[c] += plane
        return image

    def _forward_scatter(self, signal: list[np.ndarray], sigma: np.ndarray) -> list[np.ndarray]:
        """Each pixel's signal blurred by its own sigma (coarse grid, as ``sigma``)."""
        s = self.subsample
        coarse = cv2.merge([p[::s, ::s] for p in signal]) if s > 1 else cv2.merge(signal)
        return wat.forward_scatter(coarse, sigma / s)

    def _lamp_backscatter(self, coarse: np.ndarray, right: bool) -> list[np.ndarray]:
        """Lamp light scattered back along each ray, on the coarse grid (ranges ``coarse``)."""
        nodes, table = self._nodes, self._tables[int(right)]
        k = len(nodes)
        q = np.sqrt(np.minimum(coarse.ravel() * (1.0 / float(nodes[-1])), 1.0)) * (k - 1)
        i0 = np.minimum(q.astype(np.int32), k - 2)
        frac = q - i0
        # Pixel-major, channels interleaved: a pixel's two nodes and three channels share a
        # cache line or two, so the six gathers stream through the table once.
        flat = (i0 + np.arange(0, coarse.size * k, k, dtype=np.int32)) * 3
        return [
            (
                (1.0 - frac) * np.take(table, flat + c) + frac * np.take(table, flat + (c + 3))
            ).reshape(coarse.shape)
            for c in range(3)
        ]

    def expose(self, image: np.ndarray, noise_rng: np.random.Generator | None) -> np.ndarray:
        """Sensor: exposure, Poisson-Gaussian noise (Foi et al. 2008), ADC, tone curve -> uint8.

        Of the exposure, the part above the reference (``gain`` > 1) is analogue gain: the
        photon count stays that of the reference exposure, so shot noise variance grows
        with the gain and read noise with its square."""
        s = self.sensor
        x = image * np.float32(s.exposure)
        if noise_rng is not None:
            n = x.size
            start = int(noise_rng.integers(0, self._noise_bank.size - n))
            noise = self._noise_bank[start : start + n].reshape(x.shape)
            sd = np.maximum(x, 0.0)  # in place from here: fewer full-size temporaries
            sd *= np.float32(s.shot_noise * s.gain)  # fewer photons, amplified
            sd += np.float32((s.read_noise * s.gain) ** 2)
            np.sqrt(sd, out=sd)
            sd *= noise
            x += sd
        x *= TONE_CODES / TONE_RANGE
        x += 0.5
        np.clip(x, 0, TONE_CODES, out=x)
        return np.take(self._lut, x.astype(np.uint16))

    def render(
        self,
        r_wc: np.ndarray,
        centre: np.ndarray,
        time_s: float,
        right: bool,
        noise_rng: np.random.Generator | None,
        particles: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """One 8-bit RGB image (H, W, 3) of the camera with rotation ``r_wc`` at ``centre``."""
        linear, _ = self.radiance(r_wc, centre, time_s, right, particles)
        return self.expose(linear, noise_rng)


TONE_RANGE = 4.0  # linear signal mapped by the tone curve (1.0 = the knee's white point)
TONE_CODES = 65535


def tone_curve(gamma: float, knee: float) -> np.ndarray:
    """uint8 LUT over [0, TONE_RANGE]: linear below ``knee``, an exponential shoulder
    towards 1 above it (no hard clip of close, lamp-lit surfaces), then gamma."""
    x = np.arange(TONE_CODES + 1) * (TONE_RANGE / TONE_CODES)
    span = max(1.0 - knee, 1e-6)
    y = np.where(x < knee, x, knee + span * (1.0 - np.exp(-(x - knee) / span)))
    return np.round(255 * np.clip(y, 0.0, 1.0) ** (1 / gamma)).astype(np.uint8)


def _has_faces(prim: Any) -> bool:
    return bool(getattr(prim, "has_faces", False))


def _uses_faces(part: Any) -> bool:
    return bool(getattr(part, "uses_faces", False))


def _decay(distance: np.ndarray, coefficient: float) -> np.ndarray:
    """exp(-coefficient * distance), float32. The exponent is floored at -80 (the result is
    then below 2e-35 anyway): cv2.exp is 60x slower on arguments that underflow."""
    out = np.multiply(distance, np.float32(-coefficient))
    return cv2.exp(np.maximum(out, np.float32(-80.0), out=out), dst=out)


def _planes(image: np.ndarray) -> list[np.ndarray]:
    """Channel views of an (H, W, 3) image (strided: no copy; numpy reads them fast)."""
    return [image[..., c] for c in range(image.shape[2])]


def _interleaved_table(table: np.ndarray) -> np.ndarray:
    """(N, K, 3) lamp table -> one flat (N * K * 3,) array: pixel, node, channel."""
    return np.ascontiguousarray(table).ravel()


def _table_range(water: wat.Water) -> float:
    """Range beyond which lamp light scattered back is negligible (e^-8 of the beam)."""
    return float(min(60.0, 8.0 / max(float(np.min(water.c)), 0.02) / 2.0))
