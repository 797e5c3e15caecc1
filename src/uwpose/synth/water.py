"""Water: coefficients, presets, and the light that water adds to or takes from an image.

Per colour channel c (R, G, B = 600, 525, 450 nm), from ``conf/water/<preset>.yaml``:
absorption ``a`` and scattering ``b`` (1/m), beam attenuation ``c = a + b``. Image
formation follows the revised model of Akkaynak and Treibitz (CVPR 2018) with the
Jaffe-McGlamery lamp and forward-scatter terms:

    I = J exp(-beta_D z) + F(z) + B_inf (1 - exp(-beta_B z)) + B_lamp(pixel, z)

- direct signal: ``beta_D = c`` (the unscattered beam), z the range along the ray;
- backscatter of the ambient light saturates at the veiling light ``B_inf`` with its
  own coefficient ``beta_B`` (default ``a + backscatter_retained * b``: diffuse light
  is extinguished more slowly than the beam; a preset may set ``beta_B`` directly);
- forward scatter ``F``: the signal blurred by a kernel growing with range, weight
  ``exp(-G z) - exp(-c z)``, ``G = a + 0.3 b`` (STSR, Jaffe 1990);
- ``B_lamp``: light of the vehicle lamps scattered back into each pixel, integrated
  along the ray once per rig (homogeneous water, lamps fixed to the camera) with a
  Henyey-Greenstein phase function of asymmetry ``g``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from uwpose.errors import WaterError  # re-exported: uwpose.synth.water.WaterError
from uwpose.synth.schema import WaterSpec

CHANNELS = ("R", "G", "B")


@dataclass(frozen=True)
class Water:
    name: str
    a: np.ndarray  # absorption (3,), 1/m
    b: np.ndarray  # scattering (3,), 1/m
    beta_D: np.ndarray  # direct-signal attenuation (3,)
    beta_B: np.ndarray  # backscatter coefficient (3,)
    g: float  # phase-function asymmetry
    particles_per_m3: float = 0.0  # suspended particles ("marine snow") seen as specks

    @property
    def c(self) -> np.ndarray:
        return self.a + self.b

    @property
    def G(self) -> np.ndarray:
        """Forward-scatter attenuation a + 0.3 b (STSR)."""
        return self.a + 0.3 * self.b

    def as_dict(self) -> dict[str, Any]:
        round6 = lambda x: [round(float(v), 6) for v in x]  # noqa: E731
        return {
            "name": self.name,
            "a": round6(self.a),
            "b": round6(self.b),
            "c": round6(self.c),
            "beta_D": round6(self.beta_D),
            "beta_B": round6(self.beta_B),
            "g": self.g,
            "particles_per_m3": self.particles_per_m3,
        }


def _coeffs(value: Any, key: str, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise WaterError(
            f"{where}: '{key}' must be three non-negative numbers (R, G, B), got {list(value)!r}"
        )
    return arr


def water_from_spec(spec: WaterSpec, where: str) -> Water:
    """A preset's coefficients; ``beta_D`` and ``beta_B`` derived where the file omits them."""
    a, b = _coeffs(spec.a, "a", where), _coeffs(spec.b, "b", where)
    retained = spec.backscatter_retained
    beta_D = a + b if spec.beta_D is None else _coeffs(spec.beta_D, "beta_D", where)
    beta_B = a + retained * b if spec.beta_B is None else _coeffs(spec.beta_B, "beta_B", where)
    if not -0.99 < spec.g < 0.99:
        raise WaterError(f"{where}: 'g' must lie in (-0.99, 0.99), got {spec.g}")
    particles = spec.particles_per_m3
    if not np.isfinite(particles) or particles < 0:
        raise WaterError(f"{where}: 'particles_per_m3' must be >= 0, got {particles}")
    return Water(spec.name, a, b, beta_D, beta_B, spec.g, particles)


def with_particle_load(water: Water, factor: float) -> Water:
    """The same water with ``factor`` times its particles: scattering ``b``, the scattering
    part of ``beta_D`` and ``beta_B``, and the suspended specks. Absorption stays (it is
    mostly the water's own and that of dissolved matter, which neither settle nor stir up).
    """
    if factor == 1.0:
        return water
    if not np.isfinite(factor) or factor <= 0:
        raise WaterError(f"particle load factor must be positive, got {factor}")
    a = water.a
    return replace(
        water,
        b=water.b * factor,
        beta_D=a + np.maximum(water.beta_D - a, 0.0) * factor,
        beta_B=a + np.maximum(water.beta_B - a, 0.0) * factor,
        particles_per_m3=water.particles_per_m3 * factor,
    )


def mix_turbidity(clear: Water, turbid: Water, t: float) -> Water:
    """Water between two presets, log-linear in every coefficient; t=0 clear, t=1 turbid."""
    if not np.isfinite(t) or not 0.0 <= t <= 1.0:
        raise WaterError(f"--turbidity must lie in [0, 1], got {t}")

    def mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.exp((1 - t) * np.log(np.maximum(x, 1e-6)) + t * np.log(np.maximum(y, 1e-6)))

    return Water(
        f"turbidity_{t:g}",
        mix(clear.a, turbid.a),
        mix(clear.b, turbid.b),
        mix(clear.beta_D, turbid.beta_D),
        mix(clear.beta_B, turbid.beta_B),
        (1 - t) * clear.g + t * turbid.g,
        # log-linear too (shifted by one, so a clear preset without particles mixes)
        float(
            np.exp(
                (1 - t) * np.log1p(clear.particles_per_m3) + t * np.log1p(turbid.particles_per_m3)
            )
            - 1
        ),
    )


# ----------------------------------------------------------------------------- lamps


@dataclass(frozen=True)
class Lamp:
    """A vehicle lamp fixed to the rig: position and beam axis in the left-camera frame."""

    position: np.ndarray  # (3,) m
    axis: np.ndarray  # (3,) unit
    intensity: np.ndarray  # (3,) radiant intensity on the axis, per channel
    exponent: int  # beam falloff cos^M(theta)


def henyey_greenstein(cos_angle: np.ndarray, g: float) -> np.ndarray:
    return (1 - g * g) / (4 * np.pi * np.power(1 + g * g - 2 * g * cos_angle, 1.5))


def lamp_backscatter_table(
    dirs: np.ndarray,
    lamps: list[Lamp],
    offset: np.ndarray,
    water: Water,
    nodes: np.ndarray,
    work_width: int = 64,
) -> np.ndarray:
    """Lamp light scattered back along every pixel's ray, cumulative at range ``nodes``.

    ``dirs`` (H, W, 3) camera-frame unit rays; ``offset`` = this camera's position in
    the rig (left-camera) frame, so the right camera sees the lamps shifted. The
    integral is smooth across the image: it is computed on a grid ``work_width`` wide
    and resized. Returns (H*W, K, 3) float32: B_lamp at each node distance.
    """
    h, w = dirs.shape[:2]
    ww = min(w, work_width)
    wh = max(2, int(round(h * ww / w)))
    small = cv2.resize(dirs, (ww, wh), interpolation=cv2.INTER_LINEAR)
    small /= np.linalg.norm(small, axis=-1, keepdims=True)
    d = small.reshape(-1, 3).astype(np.float64)
    steps = np.linspace(0.0, float(nodes[-1]), 6 * len(nodes) + 1)[1:]
    ds = steps[1] - steps[0] if len(steps) > 1 else steps[0]
    c, beta = water.c, water.b
    radiance = np.zeros((len(steps), d.shape[0], 3))
    for lamp in lamps:  # all steps at once: (steps, pixels, 3) points in this camera's frame
        to_point = steps[:, None, None] * d[None] - (lamp.position - offset)
        dist = np.maximum(np.linalg.norm(to_point, axis=-1), 0.05)
        unit = to_point / dist[..., None]
        cos_beam = np.clip(unit @ lamp.axis, 0.0, 1.0)
        irradiance = (
            lamp.intensity
            * (cos_beam**lamp.exponent / dist**2)[..., None]
            * np.exp(-dist[..., None] * c)
        )
        # Light travels along +unit; it must turn towards the camera, along -d.
        phase = henyey_greenstein(np.sum(unit * -d[None], axis=-1), water.g)
        radiance += irradiance * phase[..., None]
    radiance *= beta * np.exp(-steps[:, None, None] * c) * ds
    cumulative = np.cumsum(radiance, axis=0)
    # Resample the cumulative integral (zero at range 0) at the node distances.
    cumulative = np.concatenate([np.zeros((1, *cumulative.shape[1:])), cumulative])
    pos = np.interp(nodes, np.concatenate([[0.0], steps]), np.arange(len(steps) + 1.0))
    i0 = np.minimum(np.floor(pos).astype(np.int64), len(steps) - 1)
    f = (pos - i0)[:, None, None]
    at_nodes = cumulative[i0] * (1 - f) + cumulative[i0 + 1] * f  # (K, pixels, 3)
    table = at_nodes.reshape(len(nodes), wh, ww, 3).astype(np.float32)
    full = np.stack(
        [cv2.resize(table[k], (w, h), interpolation=cv2.INTER_LINEAR) for k in range(len(nodes))]
    )
    return np.ascontiguousarray(full.reshape(len(nodes), h * w, 3).transpose(1, 0, 2))


def range_nodes(max_range: float, count: int) -> np.ndarray:
    """Node distances for the lamp table, denser near the camera (quadratic spacing)."""
    return (np.linspace(0.0, 1.0, count) ** 2 * max_range).astype(np.float64)


# ----------------------------------------------------------------------------- particles

PARTICLE_RANGE = 2.0  # m: farther specks are below a pixel and lost in the haze
PARTICLE_DIAMETER = (1.0e-3, 4.0e-3)  # m


def sample_particles(
    rng: np.random.Generator, density: float, tan_x: float, tan_y: float, baseline: float
) -> tuple[np.ndarray, np.ndarray]:
    """Particles (N, 3) in the left camera frame filling both cameras' view out to
    PARTICLE_RANGE, uniform in volume, and their diameters (N,) in metres."""
    volume = 4.0 * tan_x * tan_y * PARTICLE_RANGE**3 / 3.0 * 1.2  # the frustum, widened for b
    n = int(rng.poisson(density * volume))
    z = PARTICLE_RANGE * rng.random(n) ** (1.0 / 3.0)  # density ~ z^2: uniform in volume
    x = (rng.random(n) * 2.0 - 1.0) * (z * tan_x * 1.1 + baseline) + baseline / 2
    y = (rng.random(n) * 2.0 - 1.0) * z * tan_y
    diameter = rng.uniform(*PARTICLE_DIAMETER, n)
    keep = z > 0.03
    return np.stack([x, y, z], -1)[keep], diameter[keep]


# ----------------------------------------------------------------------------- forward scatter


def blur_stack(image: np.ndarray, levels: int) -> list[np.ndarray]:
    """The image blurred at sigma ~ 2^k px (k = 1..levels) by pyramid down/up sampling."""
    h, w = image.shape[:2]
    out, current = [], image
    for _ in range(levels):
        if min(current.shape[:2]) < 4:
            out.append(out[-1] if out else image)
            continue
        current = cv2.pyrDown(current)
        out.append(cv2.resize(current, (w, h), interpolation=cv2.INTER_LINEAR))
    return out


def forward_scatter(signal: np.ndarray, sigma_px: np.ndarray) -> list[np.ndarray]:
    """Blur each pixel of ``signal`` (H, W, 3) by its own sigma (H, W) in pixels.

    Blends the two pyramid levels whose blur brackets the pixel's sigma (level k has an
    effective sigma of about 2^k * 0.85 px); returns the three channel planes.
    """
    top = float(sigma_px.max())
    channels = [signal[..., c] for c in range(3)]
    if top < 0.5:
        return channels
    levels = int(np.clip(np.ceil(np.log2(top / 0.85)), 1, 6))
    stack = [signal, *blur_stack(signal, levels)]
    pos = np.clip(np.log2(np.maximum(sigma_px, 1e-3) * (1 / 0.85)), 0.0, float(levels))
    out = [np.zeros(sigma_px.shape, np.float32) for _ in range(3)]
    for k, level in enumerate(stack):
        weight = np.maximum(1.0 - np.abs(pos - float(k)), 0.0)  # hat function around level k
        if not np.any(weight):
            continue
        for c in range(3):
            out[c] += level[..., c] * weight
    return out
