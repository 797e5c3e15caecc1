"""``generate``: one scenario -> one raw recording directory, written atomically.

Order of work: resolve the settings (errors before anything is written), build the
scene and renderer, plan the passes, set the exposure once from a few noise-free
frames, then render every pass (optionally in worker processes; each frame's noise
comes from its own seeded generator, so the bytes do not depend on the number of
workers) and write bag or EuRoC folder, ground truth, ingest.yaml, scenario.json,
preview.png and trajectory.png into a temporary directory that replaces ``out`` only
when everything succeeded.
"""

from __future__ import annotations

import ctypes
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uwpose.atomic import atomic_dir, check_output_target
from uwpose.errors import ConfigError, OutputError
from uwpose.geometry import matrix_from_quat
from uwpose.synth import plots, sidecar, writers
from uwpose.synth.build import (
    SEED_PARTICLES,
    SEED_SENSOR,
    Passes,
    make_renderer,
    make_rig,
    make_scene,
    measured_poses,
    measured_sensors,
    particle_loads,
    pass_rate,
    pass_renderer,
    plan_passes,
    water_blocks,
    with_exposure,
)
from uwpose.synth.camera import StereoRig
from uwpose.synth.render import Renderer
from uwpose.synth.scene import Scene, SceneError
from uwpose.synth.settings import PASSES, Settings, resolve
from uwpose.synth.trajectory import PassMotion
from uwpose.synth.water import sample_particles

# Names of the PNG settings of EuRoC folders (scenario key ``png``) -> OpenCV's values.
PNG_FILTERS = {
    "none": cv2.IMWRITE_PNG_FILTER_NONE,
    "sub": cv2.IMWRITE_PNG_FILTER_SUB,
    "up": cv2.IMWRITE_PNG_FILTER_UP,
    "avg": cv2.IMWRITE_PNG_FILTER_AVG,
    "paeth": cv2.IMWRITE_PNG_FILTER_PAETH,
    "adaptive": cv2.IMWRITE_PNG_ALL_FILTERS,
}
PNG_STRATEGIES = {
    "default": cv2.IMWRITE_PNG_STRATEGY_DEFAULT,
    "filtered": cv2.IMWRITE_PNG_STRATEGY_FILTERED,
    "huffman_only": cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
    "rle": cv2.IMWRITE_PNG_STRATEGY_RLE,
    "fixed": cv2.IMWRITE_PNG_STRATEGY_FIXED,
}
# glibc mallopt parameters (malloc.h) and the largest mmap threshold it accepts (64-bit).
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MALLOC_KEEP_BYTES = 32 * 1024 * 1024


@dataclass(frozen=True)
class GenerateSummary:
    out: Path
    scenario: str
    frames: dict[str, int]
    size: tuple[int, int]
    water: str
    seconds: float  # everything: set-up, rendering, writing, previews
    render_seconds: float  # rendering, encoding and writing the passes

    @property
    def pairs_per_second(self) -> float:
        """Steady-state throughput of the passes (stereo pairs rendered and written per s)."""
        return sum(self.frames.values()) / max(self.render_seconds, 1e-9)


# ----------------------------------------------------------------------------- rendering

_WORKER: dict[str, Any] = {}


def _render_job(job: tuple[int, int, int, list, list, float]) -> tuple[bytes, bytes]:
    """Render and encode one stereo pair (runs in a worker process or in-process).

    ``job`` = (pass index, frame index, water block, left camera position, quaternion,
    time in pass); the block picks the renderer of that block's water.
    """
    pass_index, frame, block, position, quat, time_s = job
    renderer: Renderer = _WORKER["renderers"][block]
    r_wl = matrix_from_quat(quat)
    centre = np.asarray(position)
    particles = _particles(renderer, r_wl, centre, pass_index, frame)
    encoded = []
    for right in (False, True):
        c = centre + r_wl @ np.array([renderer.rig.baseline, 0.0, 0.0]) if right else centre
        noise = np.random.default_rng([_WORKER["seed"], SEED_SENSOR, pass_index, frame, int(right)])
        rgb = renderer.render(r_wl, c, time_s, right, noise, particles)
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)  # SIMD: 40x faster than rgb[..., ::-1]
        ok, data = cv2.imencode(_WORKER["ext"], bgr, _WORKER["params"])
        if not ok:
            raise OSError(f"encoding {_WORKER['ext']} failed for frame {frame}")
        encoded.append(data.tobytes())
    return encoded[0], encoded[1]


def _particles(
    renderer: Renderer, r_wl: np.ndarray, centre: np.ndarray, pass_index: int, frame: int
):
    """This frame's suspended particles (world frame), shared by both cameras; None if none."""
    density = renderer.water.particles_per_m3
    if density <= 0:
        return None
    k = renderer.rig.intrinsics
    rng = np.random.default_rng([_WORKER["seed"], SEED_PARTICLES, pass_index, frame])
    tan_x, tan_y = (k.width / 2) / k.fx, (k.height / 2) / k.fy
    local, diameter = sample_particles(rng, density, tan_x, tan_y, renderer.rig.baseline)
    return centre + local @ r_wl.T, diameter


def keep_freed_memory() -> bool:
    """Make glibc keep freed image buffers for reuse instead of returning them to the OS.

    A frame allocates and frees some hundred planes of 1-5 MB. glibc's adaptive
    thresholds sometimes hand them back to the OS after every frame, and every page of the
    next frame's planes then faults in afresh (~7,000 faults per pair at 640x480, 15-20 %
    of the CPU time). Fixed thresholds keep them in the heap: a few hundred MB at most per
    process. Returns False where the C library has no ``mallopt`` (not glibc).
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    keep = mallopt(M_MMAP_THRESHOLD, MALLOC_KEEP_BYTES)
    return bool(keep and mallopt(M_TRIM_THRESHOLD, 8 * MALLOC_KEEP_BYTES))


def render_pairs(jobs: list, workers: int) -> Iterator[tuple[bytes, bytes]]:
    keep_freed_memory()  # before forking: the workers inherit it
    if workers <= 1 or len(jobs) < 8:
        yield from map(_render_job, jobs)
        return
    # OpenCV's thread pool does not survive fork: stop using it before forking (the
    # children run OpenCV single-threaded, one process per core), restore it after.
    if "fork" not in multiprocessing.get_all_start_methods():  # workers inherit the renderer
        yield from map(_render_job, jobs)
        return
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            yield from pool.imap(_render_job, jobs, chunksize=4)
    finally:
        cv2.setNumThreads(threads)


# ----------------------------------------------------------------------------- output


def check_output(out: Path) -> None:
    """Fail before rendering if ``out`` cannot be written (nothing is created here)."""
    check_output_target(out, "--out")


def _created_parents(out: Path) -> list[Path]:
    missing, p = [], out.parent
    while not p.exists():
        missing.append(p)
        p = p.parent
    return missing


def write_pass(
    root: Path,
    settings: Settings,
    rig: StereoRig,
    index: int,
    motion: PassMotion,
    stamps: np.ndarray,
    workers: int,
    keep: set[int],
    log: Callable[[str], None],
    scene_world: str = "tank",
    surface_z: float = 0.0,
) -> dict[int, bytes]:
    """Render one pass into its bag or EuRoC folder; returns the left images at ``keep``.

    ``surface_z``: world height of the scene's water surface (the pressure sensor's zero)."""
    positions, quats = motion.poses_at(stamps)
    sensors = measured_sensors(settings, index, motion, stamps, surface_z)
    t0 = int(stamps[0])
    blocks = water_blocks(len(stamps), len(_WORKER["renderers"]))
    jobs = [
        (index, k, int(blocks[k]), positions[k].tolist(), quats[k].tolist(), (int(s) - t0) / 1e9)
        for k, s in enumerate(stamps)
    ]
    kept: dict[int, bytes] = {}
    if settings.format == "rosbag":
        writer = writers.BagWriter(root / "bags" / motion.name, rig, scene_world)
        writer.queue_poses(*measured_poses(settings, index, motion, stamps))
        writer.queue_sensors(sensors, settings.spec.sensors)
        writers.write_ground_truth(
            root / "ground_truth" / f"{motion.name}.csv", stamps, positions, quats
        )
    else:
        writer = writers.EurocWriter(root / motion.name, rig, pass_rate(motion, stamps))
        writer.write_sensors(sensors, settings.spec.sensors)
    step = max(50, len(jobs) // 10)
    for k, (left, right) in enumerate(render_pairs(jobs, workers)):
        writer.write_frame(int(stamps[k]), left, right)
        if k in keep:
            kept[k] = left
        if (k + 1) % step == 0 or k + 1 == len(jobs):
            log(f"  {motion.name}: {k + 1}/{len(jobs)} pairs")
    if settings.format == "rosbag":
        writer.close()
    else:
        dt = 1_000_000  # 1 ms central difference for the EuRoC velocity columns
        ahead, _ = motion.poses_at(stamps + dt)
        behind, _ = motion.poses_at(stamps - dt)
        imu = sensors.imu
        biases = np.concatenate([imu.gyro_bias, imu.accel_bias], axis=1)
        at_images = np.stack(
            [np.interp(stamps, imu.stamps_ns, biases[:, i]) for i in range(6)], axis=1
        )
        writer.close(stamps, positions, quats, (ahead - behind) / (2 * dt / 1e9), at_images)
    return kept


def encoding(settings: Settings) -> dict[str, Any]:
    """Image codec of the recording: JPEG in bags, lossless PNG in EuRoC folders (its zlib
    level, filter and strategy from the scenario's ``png``)."""
    if settings.format == "rosbag":
        quality = settings.spec.jpeg_quality
        return {"ext": ".jpg", "params": [cv2.IMWRITE_JPEG_QUALITY, quality]}
    png = settings.spec.png
    where = f"scenario {settings.scenario!r}: png"
    level = png.compression
    if not 0 <= level <= 9:
        raise ConfigError(f"{where}.compression must be a zlib level 0..9, got {level!r}")
    params = [cv2.IMWRITE_PNG_COMPRESSION, level]
    for key, names, cv_key in (
        ("filter", PNG_FILTERS, cv2.IMWRITE_PNG_FILTER),
        ("strategy", PNG_STRATEGIES, cv2.IMWRITE_PNG_STRATEGY),
    ):
        name = getattr(png, key)
        if name not in names:
            raise ConfigError(f"{where}.{key} must be one of {sorted(names)}, got {name!r}")
        params += [cv_key, names[name]]
    return {"ext": ".png", "params": params}


def _write_recording(
    root: Path,
    settings: Settings,
    scene: Scene,
    rig: StereoRig,
    renderer: Renderer,
    pass_renderers: dict[str, list[Renderer]],
    passes: Passes,
    workers: int,
    preview: bool,
    log: Callable[[str], None],
) -> float:
    """All passes and side files into ``root``; returns the seconds spent on the passes.

    ``pass_renderers``: the recording's ``renderer`` in the water of each block of each
    pass."""
    per_pass = settings.spec.preview.frames_per_pass
    kept = {}
    started = time.perf_counter()
    for index, name in enumerate(PASSES):
        motion, stamps = passes[name]
        _WORKER["renderers"] = pass_renderers[name]
        keep = set(np.linspace(0, len(stamps) - 1, per_pass).round().astype(int).tolist())
        kept[name] = write_pass(
            root,
            settings,
            rig,
            index,
            motion,
            stamps,
            workers,
            keep,
            log,
            scene.world_name,
            scene.lighting.ambient.surface_z,
        )
    render_seconds = time.perf_counter() - started
    config = writers.ingest_config(
        settings.format,
        scene.world_name,
        scene.world_frame,
        list(PASSES),
        settings.spec.sensors,
        scene.lighting.ambient.surface_z,
    )
    writers.write_kalibr_imucam(root / writers.KALIBR_FILE, rig, settings.spec.sensors)
    writers.write_ingest_yaml(root / "ingest.yaml", config)
    record = sidecar.scenario_record(settings, scene, rig, renderer, passes)
    (root / "scenario.json").write_text(json.dumps(record, indent=2) + "\n")
    if preview:
        sheet = sidecar.preview_sheet(settings, scene, passes, kept)
        plots.write_png(root / "preview.png", sheet)
        paths, outline = sidecar.dense_paths(passes), sidecar.scene_outline(scene)
        plots.trajectory_plot(root / "trajectory.png", paths, outline, settings.scenario)
    return render_seconds


# ----------------------------------------------------------------------------- entry point


def generate(
    scenario: str,
    out: str | os.PathLike,
    *,
    frames: int | None = None,
    seed: int | None = None,
    water: str | None = None,
    turbidity: float | None = None,
    size: str | tuple[int, int] | None = None,
    baseline: float | None = None,
    caustics: float | None = None,
    water_variation: float | None = None,
    workers: int = 1,
    preview: bool = True,
    log: Callable[[str], None] = lambda message: None,
) -> GenerateSummary:
    """Generate one scenario into ``out`` (replaced atomically); see the module docstring."""
    started = time.perf_counter()
    out = Path(out)
    settings = resolve(
        scenario, frames, seed, water, turbidity, size, baseline, caustics, water_variation
    )
    check_output(out)
    codec = encoding(settings)
    scene = make_scene(settings)
    rig = make_rig(settings)
    renderer = make_renderer(settings, scene, rig, settings.water)
    passes = plan_passes(settings)
    try:
        with_exposure(settings, renderer, passes)
    except SceneError as exc:
        raise ConfigError(
            f"scenario {scenario!r}: the trajectory leaves the scene ({exc})"
        ) from None
    loads = particle_loads(settings)  # set-up, as the exposure: not in the passes' time
    by_load = {v: pass_renderer(settings, renderer, v) for v in set(sum(loads.values(), []))}
    pass_renderers = {name: [by_load[v] for v in loads[name]] for name in PASSES}
    _WORKER.update(seed=settings.seed, **codec)
    new_parents = _created_parents(out)
    log(
        f"generate {scenario}: {settings.frames} pairs at {settings.size[0]}x{settings.size[1]}, "
        f"water {settings.water_label}"
    )
    try:
        with atomic_dir(out) as tmp:
            render_seconds = _write_recording(
                tmp, settings, scene, rig, renderer, pass_renderers, passes, workers, preview, log
            )
    except OutputError as exc:
        message = str(exc)  # a full disk or a second writer: it names out already
        raise OutputError(
            message if message.startswith(f"{out}:") else f"--out {out}: {message}"
        ) from None
    except BaseException:
        for parent in new_parents:  # leave nothing behind, not even the folders made for out
            if parent.is_dir() and not any(parent.iterdir()):
                parent.rmdir()
        raise
    finally:
        _WORKER.clear()
    return GenerateSummary(
        out,
        scenario,
        dict(settings.frames),
        settings.size,
        settings.water_label,
        time.perf_counter() - started,
        render_seconds,
    )
