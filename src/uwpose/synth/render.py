"""The renderer: analytic ray casting, lamp and ambient lighting, water, sensor.

Why a ray caster in numpy rather than a rasteriser (pyrender/EGL): it runs headless
on any CPU with nothing but numpy and OpenCV, is bit-for-bit deterministic, gives the
exact range along every ray (which the water model needs per pixel), and the scenes
here are a few dozen analytic primitives, so per-pixel cost stays a few dozen
vectorised array operations. Each primitive is tested only inside the image
rectangle its bounding box projects to.

Per camera and frame: world rays -> nearest hit (distance, part) -> per-part texture
coordinates and normals -> one ``cv2.remap`` into the texture atlas -> lamps and
ambient light -> water (``uwpose.synth.water``: attenuation, veiling light, forward
scatter, lamp backscatter, suspended particles) -> sensor (exposure, Poisson-Gaussian
noise, 16-bit ADC, a tone curve with a highlight shoulder and gamma, 8 bits).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from uwpose.synth import textures as tex
from uwpose.synth import water as wat
from uwpose.synth.camera import StereoRig
from uwpose.synth.scene import Scene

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
    knee: float = 0.8  # highlights above this roll off smoothly instead of clipping


def lighting_from_config(
    spec: dict[str, Any], lamps: list[wat.Lamp], caustics: float | None
) -> Lighting:
    ambient = spec.get("ambient", {})
    caustic = spec.get("caustics", {})
    return Lighting(
        ambient_colour=np.asarray(ambient.get("colour", [1.0, 1.0, 1.0]), np.float64),
        ambient_irradiance=float(ambient.get("irradiance", 1.0)),
        ambient_from_above=float(ambient.get("from_above", 0.7)),
        surface_z=float(ambient.get("surface_z", 0.0)),
        veil_gain=float(ambient.get("veil_gain", 0.3)),
        lamps=tuple(lamps),
        caustic_strength=float(caustic.get("strength", 0.0) if caustics is None else caustics),
        caustic_period_m=float(caustic.get("period_m", 0.3)),
        caustic_speed_mps=float(caustic.get("speed_mps", 0.05)),
        emission_colour=np.asarray(spec.get("emission_colour", [1.0, 1.0, 1.0]), np.float64),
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
            _planar_table(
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
        self._water_lut = water_table(water)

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
        self._emission = np.array([0.0] + [p.emission for p in parts], np.float32)
        self._caustic_parts = np.array([False] + [p.caustics for p in parts])

    def _upsample(self, planes: list[np.ndarray]) -> list[np.ndarray]:
        """Coarse planes (sampled at every ``subsample``-th pixel) back onto the pixel grid."""
        if self.subsample == 1:
            return planes
        h, w = self.shape
        if self.subsample == 2:  # pyrUp puts coarse sample i on pixel 2i: aligned, and fast
            return _planes(cv2.pyrUp(cv2.merge(planes))[:h, :w])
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

    def _screen_box(self, corners: np.ndarray | None, r_wc: np.ndarray, centre: np.ndarray):
        """Pixel rectangle (y0, y1, x0, x1) a bounding box can cover; None if off screen."""
        h, w = self.shape
        if corners is None:
            return 0, h, 0, w
        cam = (corners - centre) @ r_wc  # rows: corners in the camera frame
        if np.all(cam[:, 2] <= 0):
            return None
        if np.any(cam[:, 2] <= NEAR):
            return 0, h, 0, w
        uv = self.rig.intrinsics.project(cam)
        x0, y0 = np.floor(uv.min(axis=0)).astype(int)
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x0 >= x1 or y0 >= y1:
            return None
        return y0, y1, x0, x1

    def cast(self, r_wc: np.ndarray, centre: np.ndarray):
        """Nearest hit along every pixel ray: (distance, part id or -1, world dirs)."""
        (dx, dy, dz), inv = self._world_rays(r_wc)
        t = np.full(self.shape, np.inf, np.float32)
        pid = np.full(self.shape, -1, np.int16)
        for prim, offset in zip(self.scene.primitives, self._part_offset, strict=True):
            box = self._screen_box(prim.corners(), r_wc, centre)
            if box is None:
                continue
            y0, y1, x0, x1 = box
            sub = (slice(y0, y1), slice(x0, x1))
            tk, pk = prim.intersect(centre, dx[sub], dy[sub], dz[sub], tuple(i[sub] for i in inv))
            closer = tk < t[sub]
            t[sub][closer] = tk[closer]
            pid[sub][closer] = pk[closer] + offset
        return t, pid, (dx, dy, dz)

    def _surfaces(self, pid: np.ndarray, points: tuple[np.ndarray, ...]):
        """Atlas coordinates and unit normals of every hit, one vectorised call per part."""
        n = pid.size
        flat = pid.ravel()
        map_x = np.full(n, -16.0, np.float32)  # outside the atlas: remap returns 0 (water)
        map_y = np.full(n, -16.0, np.float32)
        normals = [np.zeros(n, np.float32) for _ in range(3)]
        order = np.argsort(flat, kind="stable")
        counts = np.bincount(flat.astype(np.int64) + 1, minlength=len(self.scene.parts) + 1)
        start = counts[0]
        px, py, pz = (p.ravel() for p in points)
        for part, count in zip(self.scene.parts, counts[1:], strict=True):
            if count == 0:
                continue
            idx = order[start : start + count]
            start += count
            u, v, nx, ny, nz = part.surface(px[idx], py[idx], pz[idx])
            tile = self.tiles[part.index]
            tu = u * tile.ppm
            tu = np.mod(tu, tile.width) if tile.wrap_u else np.clip(tu, 0.0, tile.width)
            map_x[idx] = tile.x0 + tu - 0.5
            map_y[idx] = tile.y0 + np.clip(v * tile.ppm, 0.0, tile.height) - 0.5
            normals[0][idx], normals[1][idx], normals[2][idx] = nx, ny, nz
        h, w = self.shape
        return map_x.reshape(h, w), map_y.reshape(h, w), [nn.reshape(h, w) for nn in normals]

    # ------------------------------------------------------------------ light

    def _irradiance(
        self, points, normals, pid, r_wc, centre, right: bool, time_s: float
    ) -> list[np.ndarray]:
        """Ambient + lamp irradiance planes (R, G, B) on the coarse grid."""
        s = self.subsample
        points = [np.ascontiguousarray(p[::s, ::s]) for p in points]
        normals = [np.ascontiguousarray(n[::s, ::s]) for n in normals]
        pid = pid[::s, ::s]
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
        rng_ = np.where(hit, t, FAR).astype(np.float32)
        reach = np.where(hit, t, 0.0).astype(np.float32)
        c0 = centre.tolist()
        points = (c0[0] + reach * dx, c0[1] + reach * dy, c0[2] + reach * dz)
        map_x, map_y, (nx, ny, nz) = self._surfaces(pid, points)
        flip = np.where(nx * dx + ny * dy + nz * dz > 0, -1.0, 1.0).astype(
            np.float32
        )  # face the camera
        normals = (nx * flip, ny * flip, nz * flip)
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
            self._irradiance(points, normals, pid, r_wc, centre, right, time_s)
        )
        signal = [albedo[c] * irradiance[c] for c in range(3)]
        if np.any(self._emission):
            emission = self._emission[pid + 1]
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
        sigma = spread * np.minimum(rng_, 50.0)
        scatter = scatter and float(sigma.max()) > 1.0
        # Every term of the water model is a function of range alone: one table look-up
        # per pixel gives all nine (attenuation, veiling fraction, forward-scatter weight).
        q = np.sqrt(np.minimum(rng_ * (1.0 / WATER_LUT_RANGE), 1.0)) * (WATER_LUT_SIZE - 1)
        terms = np.take(self._water_lut, (q + 0.5).astype(np.int32), axis=0)
        image = [signal[c] * terms[..., c] + veil[c] * terms[..., 3 + c] for c in range(3)]
        if scatter:
            for c, plane in enumerate(self._forward_scatter(signal, sigma)):
                image[c] += plane * terms[..., 6 + c]
        if light.lamps:
            for c, plane in enumerate(self._upsample(self._lamp_backscatter(rng_, right))):
                image[c] += plane
        return image

    def _forward_scatter(self, signal: list[np.ndarray], sigma: np.ndarray) -> list[np.ndarray]:
        """Each pixel's signal blurred by its own sigma, on the coarse grid (it is blurry)."""
        s = self.subsample
        coarse = cv2.merge([p[::s, ::s] for p in signal]) if s > 1 else cv2.merge(signal)
        return self._upsample(
            wat.forward_scatter(coarse, np.ascontiguousarray(sigma[::s, ::s]) / s)
        )

    def _lamp_backscatter(self, rng_: np.ndarray, right: bool) -> list[np.ndarray]:
        s = self.subsample
        coarse = rng_[::s, ::s]
        nodes, table = self._nodes, self._tables[int(right)]
        k, n = len(nodes), coarse.size
        q = np.sqrt(np.minimum(coarse.ravel() * (1.0 / float(nodes[-1])), 1.0)) * (k - 1)
        i0 = np.minimum(q.astype(np.int32), k - 2)
        frac = q - i0
        flat = i0 * n + np.arange(n, dtype=np.int32)
        return [
            ((1.0 - frac) * np.take(tc, flat) + frac * np.take(tc, flat + n)).reshape(coarse.shape)
            for tc in table
        ]

    def expose(self, image: np.ndarray, noise_rng: np.random.Generator | None) -> np.ndarray:
        """Sensor: gain, Poisson-Gaussian noise (Foi et al. 2008), ADC, tone curve -> uint8."""
        s = self.sensor
        x = image * np.float32(s.exposure)
        if noise_rng is not None:
            n = x.size
            start = int(noise_rng.integers(0, self._noise_bank.size - n))
            noise = self._noise_bank[start : start + n].reshape(x.shape)
            x += (
                np.sqrt(np.maximum(x, 0.0) * np.float32(s.shot_noise) + np.float32(s.read_noise**2))
                * noise
            )
        code = np.clip(x * (TONE_CODES / TONE_RANGE) + 0.5, 0, TONE_CODES).astype(np.uint16)
        return self._lut[code]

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


WATER_LUT_SIZE = 65536  # range samples, sqrt-spaced: 0.3 mm apart at 1 m, 1 mm at 10 m
WATER_LUT_RANGE = 100.0  # m; beyond it (and for rays that hit nothing) the infinite-range row


def water_table(water: wat.Water) -> np.ndarray:
    """(WATER_LUT_SIZE, 9) float32: per channel exp(-beta_D z), 1 - exp(-beta_B z) and the
    forward-scatter weight max(exp(-G z) - exp(-c z), 0), at sqrt-spaced ranges z."""
    z = (np.linspace(0.0, 1.0, WATER_LUT_SIZE) ** 2 * WATER_LUT_RANGE)[:, None]
    att = np.exp(-z * water.beta_D)
    veil = 1.0 - np.exp(-z * water.beta_B)
    fs = np.maximum(np.exp(-z * water.G) - np.exp(-z * water.c), 0.0)
    table = np.concatenate([att, veil, fs], axis=1)
    table[-1] = [0.0] * 3 + [1.0] * 3 + [0.0] * 3  # infinitely far: only veiling light
    return table.astype(np.float32)


TONE_RANGE = 4.0  # linear signal mapped by the tone curve (1.0 = the knee's white point)
TONE_CODES = 65535


def tone_curve(gamma: float, knee: float) -> np.ndarray:
    """uint8 LUT over [0, TONE_RANGE]: linear below ``knee``, an exponential shoulder
    towards 1 above it (no hard clip of close, lamp-lit surfaces), then gamma."""
    x = np.arange(TONE_CODES + 1) * (TONE_RANGE / TONE_CODES)
    span = max(1.0 - knee, 1e-6)
    y = np.where(x < knee, x, knee + span * (1.0 - np.exp(-(x - knee) / span)))
    return np.round(255 * np.clip(y, 0.0, 1.0) ** (1 / gamma)).astype(np.uint8)


def _planes(image: np.ndarray) -> list[np.ndarray]:
    """Channel views of an (H, W, 3) image (strided: no copy; numpy reads them fast)."""
    return [image[..., c] for c in range(image.shape[2])]


def _planar_table(table: np.ndarray) -> list[np.ndarray]:
    """(N, K, 3) lamp table -> per channel a flat (K * N,) array, node-major."""
    return [np.ascontiguousarray(table[:, :, c].T).ravel() for c in range(3)]


def _table_range(water: wat.Water) -> float:
    """Range beyond which lamp light scattered back is negligible (e^-8 of the beam)."""
    return float(min(60.0, 8.0 / max(float(np.min(water.c)), 0.02) / 2.0))
