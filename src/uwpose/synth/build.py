"""The parts of a recording, built from its resolved settings: scene, rig, lamps,
renderer, the passes' motion and stamps, the exposure and the tracker's measurements.

Every random stream has its own sub-seed, so changing one never shifts another.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.stats import norm

from uwpose.errors import ConfigError
from uwpose.geometry import matrix_from_quat
from uwpose.synth.camera import Intrinsics, StereoRig
from uwpose.synth.render import Renderer, Sensor, lighting_from_config
from uwpose.synth.scene import Scene, build_scene
from uwpose.synth.sensors import PassSensors, simulate_pass
from uwpose.synth.settings import PASSES, Settings, load_scene, load_water
from uwpose.synth.trajectory import (
    Limits,
    PassMotion,
    TrajectoryError,
    Wobble,
    make_plan,
    tracking_noise,
)
from uwpose.synth.water import Lamp, Water, with_particle_load

SEED_TEXTURES, SEED_WOBBLE, SEED_TRACKING, SEED_SENSOR, SEED_PARTICLES, SEED_WATER = range(1, 7)
# The navigation sensors' streams (uwpose.synth.sensors): SEED_SENSOR is the camera's.
SEED_GYRO, SEED_ACCEL, SEED_DEPTH, SEED_DVL = range(7, 11)

Passes = dict[str, tuple[PassMotion, np.ndarray]]


def make_rig(settings: Settings) -> StereoRig:
    w, h = settings.size
    return StereoRig(Intrinsics.from_hfov(w, h, settings.spec.camera.hfov_deg), settings.baseline)


def make_lamps(settings: Settings) -> list[Lamp]:
    """Lamps of the rig config, positions relative to the cameras' midpoint -> left frame."""
    rig = settings.spec.rig
    lamps = []
    for spec in rig.lamps:
        axis = np.asarray(spec.axis, float)
        lamps.append(
            Lamp(
                position=np.asarray(spec.position, float)
                + np.array([settings.baseline / 2, 0.0, 0.0]),
                axis=axis / np.linalg.norm(axis),
                intensity=np.asarray(spec.intensity, float) * rig.lamp_gain,
                exponent=spec.exponent,
            )
        )
    return lamps


def make_sensor(settings: Settings, exposure: float = 1.0) -> Sensor:
    s = settings.spec.sensor
    return Sensor(
        exposure=exposure,
        shot_noise=s.shot_noise,
        read_noise=s.read_noise,
        gamma=s.gamma,
        knee=s.highlight_knee,
        forward_scatter_angle=s.forward_scatter_angle,
    )


def make_scene(settings: Settings) -> Scene:
    spec, folder = load_scene(settings.scene)
    try:
        return build_scene(spec, np.random.default_rng([settings.seed, SEED_TEXTURES]), folder)
    except ValueError as exc:
        raise ConfigError(f"scene {settings.scene!r}: {exc}") from None


def make_renderer(
    settings: Settings, scene: Scene, rig: StereoRig, water: Water, atlas=None
) -> Renderer:
    lighting = lighting_from_config(scene.lighting, make_lamps(settings), settings.caustics)
    return Renderer(
        scene,
        rig,
        water,
        lighting,
        make_sensor(settings),
        settings.spec.texture_filter_range_m,
        settings.seed,
        subsample=settings.spec.render.subsample,
        atlas=atlas,
    )


def particle_loads(settings: Settings) -> dict[str, list[float]]:
    """Particle load of each pass's water blocks, relative to the preset's (one per block).

    The passes are separate recordings, and in a real tank the particles settle and are
    stirred up again between them; constant water would let a model read its position
    from the haze level alone (docs/architecture.md, "Water between recordings"). The
    training pass is a session of several dives: ``train_water.blocks`` runs of
    consecutive frames cycle through ``train_water.levels`` loads, the quantiles of
    exp(N(0, water_variation)), so that every part of the route is trained in more than
    one water. val and test draw one load each, inside the range of the training levels
    (a re-inspection in water that was trained on); unexplored draws its own freely."""
    sd = settings.water_variation
    levels, blocks = _train_water(settings)
    z_levels = norm.ppf((np.arange(levels) + 0.5) / levels)  # one level: [0], the preset
    rng = np.random.default_rng([settings.seed, SEED_WATER])
    order = np.concatenate([rng.permutation(levels) for _ in range(-(-blocks // levels))])
    loads = {"train": [float(np.exp(sd * z_levels[k])) for k in order[:blocks]]}
    for i, name in enumerate(PASSES[1:], start=1):
        z = np.random.default_rng([settings.seed, SEED_WATER, i]).normal()
        if name != "unexplored":
            z = float(np.clip(z, z_levels.min(), z_levels.max()))
        loads[name] = [float(np.exp(sd * z))]
    return loads


def _train_water(settings: Settings) -> tuple[int, int]:
    levels, blocks = settings.spec.train_water.levels, settings.spec.train_water.blocks
    if levels < 1 or blocks < levels:
        raise ConfigError(
            f"scenario {settings.scenario!r}: train_water: expected 1 <= levels <= blocks, "
            f"got levels {levels}, blocks {blocks}"
        )
    return levels, blocks


def water_blocks(frames: int, blocks: int) -> np.ndarray:
    """Block index of each of ``frames`` consecutive frames cut into ``blocks`` runs."""
    return np.arange(frames) * blocks // max(frames, 1)


def pass_renderer(settings: Settings, renderer: Renderer, load: float) -> Renderer:
    """The recording's renderer in a pass's water (same exposure and gain: the camera
    settings of the session do not change between its recordings)."""
    if load == 1.0:
        return renderer
    water = with_particle_load(renderer.water, load)
    out = make_renderer(
        settings, renderer.scene, renderer.rig, water, (renderer.atlas, renderer.tiles)
    )
    out.sensor = renderer.sensor
    return out


def plan_passes(settings: Settings) -> dict[str, tuple[PassMotion, np.ndarray]]:
    """Motion and image stamps (ns) of each pass; passes follow each other in time."""
    camera, traj = settings.spec.camera, settings.spec.trajectory
    rate = camera.rate_hz
    t0 = int(round(camera.start_time_s * 1e9))
    gap = int(round(camera.pass_gap_s * 1e9))
    out = {}
    for index, name in enumerate(PASSES):
        n = settings.frames[name]
        try:
            plan = make_plan(traj, name)
        except TrajectoryError as exc:
            raise ConfigError(f"scenario {settings.scenario!r}: {exc}") from None
        duration = max((n - 1) / rate, plan.min_duration(Limits.of(traj)))
        period_ns = int(round(duration * 1e6 / (n - 1))) * 1000  # whole microseconds
        stamps = t0 + np.arange(n, dtype=np.int64) * period_ns
        duration = (n - 1) * period_ns / 1e9
        jitter = Wobble.random(
            np.random.default_rng([settings.seed, SEED_WOBBLE, index]),
            traj.wobble.position_m,
            traj.wobble.angle_deg,
            traj.wobble.band_hz,
        )
        out[name] = (PassMotion(name, plan, jitter, t0, duration), stamps)
        t0 = int(stamps[-1]) + gap
    return out


def pass_rate(motion: PassMotion, stamps: np.ndarray) -> float:
    """Images per second of a pass (below the camera rate when its route is long)."""
    return round((len(stamps) - 1) / motion.duration_s, 6)


def calibrate_exposure(
    settings: Settings, renderer: Renderer, passes: dict[str, tuple[PassMotion, np.ndarray]]
) -> float:
    """Fixed exposure for the whole recording: a percentile of noise-free frames -> target."""
    sensor = settings.spec.sensor
    if sensor.exposure != "auto":
        return float(sensor.exposure)
    values = []
    for motion, stamps in passes.values():
        picks = stamps[np.linspace(0, len(stamps) - 1, 3).round().astype(int)]
        pos, quat = motion.poses_at(picks)
        for p, q, t in zip(pos, quat, picks, strict=True):
            linear, _ = renderer.radiance(matrix_from_quat(q), p, (t - picks[0]) / 1e9, right=False)
            values.append(linear.max(axis=-1).ravel())
    level = float(np.percentile(np.concatenate(values), sensor.exposure_percentile))
    return sensor.exposure_target / max(level, 1e-6)


def measured_poses(settings: Settings, index: int, motion: PassMotion, stamps: np.ndarray):
    """Tracker stamps (own rate, offset from the images) and noisy poses."""
    topic = settings.spec.pose_topic
    rate, margin = topic.rate_hz, topic.margin_s
    start = int(stamps[0]) - int(round(margin * 1e9)) + int(round(topic.offset_s * 1e9))
    end = int(stamps[-1]) + int(round(margin * 1e9))
    count = int((end - start) * rate / 1e9) + 1
    rng = np.random.default_rng([settings.seed, SEED_TRACKING, index])
    # The tracker's own clock: nominal rate plus timing jitter, so the offsets to the
    # image stamps vary (jitter stays far below the period: stamps keep increasing).
    jitter = rng.normal(0.0, topic.jitter_s * 1e9, count).clip(-0.25e9 / rate, 0.25e9 / rate)
    pose_stamps = start + np.round(np.arange(count) * 1e9 / rate + jitter).astype(np.int64)
    pos, quat = motion.poses_at(pose_stamps)
    noise = settings.spec.tracking_noise
    pos, quat = tracking_noise(pos, quat, rng, noise.position_m, noise.rotation_deg)
    return pose_stamps, pos, quat


def measured_sensors(
    settings: Settings, index: int, motion: PassMotion, stamps: np.ndarray, surface_z: float
) -> PassSensors:
    """IMU, pressure and DVL readings of a pass (``surface_z``: the scene's water surface)."""
    seeds = {"gyro": SEED_GYRO, "accel": SEED_ACCEL, "depth": SEED_DEPTH, "dvl": SEED_DVL}
    rngs = {k: np.random.default_rng([settings.seed, v, index]) for k, v in seeds.items()}
    return simulate_pass(settings.spec.sensors, surface_z, motion, stamps, rngs)


def sensor_gain(settings: Settings, renderer: Renderer, passes: Passes, exposure: float) -> float:
    """Analogue gain of a recording. The camera's shutter and aperture are set for the
    reference water (``sensor.gain_reference``; the shutter is bounded by motion blur at
    the frame rate), so a darker water reaches the exposure target by gain, with fewer
    photons per grey level: gain = exposure / reference exposure, at least 1."""
    reference = settings.spec.sensor.gain_reference
    if not reference or reference == renderer.water.name:
        return 1.0
    water = load_water(reference)
    ref = make_renderer(
        settings, renderer.scene, renderer.rig, water, (renderer.atlas, renderer.tiles)
    )
    return max(exposure / calibrate_exposure(settings, ref, passes), 1.0)


def with_exposure(settings: Settings, renderer: Renderer, passes: Passes) -> Renderer:
    """The renderer with its exposure (and the gain part of it) set for the recording."""
    exposure = calibrate_exposure(settings, renderer, passes)
    gain = sensor_gain(settings, renderer, passes, exposure)
    renderer.sensor = replace(renderer.sensor, exposure=exposure, gain=gain)
    return renderer
