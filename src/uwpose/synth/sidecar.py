"""The side files of a recording: scenario.json, preview.png and trajectory.png."""

from __future__ import annotations

from dataclasses import asdict, replace
from importlib.metadata import version
from typing import Any

import cv2
import numpy as np

from uwpose import __version__
from uwpose.geometry import matrix_from_quat
from uwpose.synth import plots
from uwpose.synth.build import (
    Passes,
    make_renderer,
    make_rig,
    particle_loads,
    pass_rate,
    with_exposure,
)
from uwpose.synth.camera import StereoRig
from uwpose.synth.render import Renderer
from uwpose.synth.scene import Room, Scene
from uwpose.synth.settings import Settings, load_water


def preview_sheet(
    settings: Settings, scene: Scene, passes: Passes, kept: dict[str, dict[int, bytes]]
) -> np.ndarray:
    """Rows: left frames of each pass; last row: one pose through each water preset."""
    cfg = settings.spec.preview
    width = cfg.tile_width
    rows = []
    for name, images in kept.items():
        row = []
        for k, data in sorted(images.items()):
            bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            row.append((bgr[..., ::-1], f"{name} #{k}"))
        rows.append(row)
    motion, stamps = passes["train"]
    pick = stamps[len(stamps) // 3 : len(stamps) // 3 + 1]
    pos, quat = motion.poses_at(pick)
    small = replace(settings, size=(width, int(round(width * settings.size[1] / settings.size[0]))))
    rig = make_rig(small)
    row, atlas = [], None
    for water_name in cfg.waters:
        water = load_water(water_name)
        renderer = with_exposure(small, make_renderer(small, scene, rig, water, atlas), passes)
        atlas = (renderer.atlas, renderer.tiles)
        rgb = renderer.render(
            matrix_from_quat(quat[0]), pos[0], 0.0, False, np.random.default_rng(0)
        )
        row.append((rgb, water_name))
    rows.append(row)
    return plots.contact_sheet(rows, width)


def dense_paths(passes: Passes) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each pass's true path sampled finely (for the plot) and its image positions."""
    out = {}
    for name, (motion, stamps) in passes.items():
        fine = np.linspace(int(stamps[0]), int(stamps[-1]), 2000).astype(np.int64)
        pos, quat = motion.poses_at(fine)
        out[name] = (pos, quat, motion.poses_at(stamps)[0])
    return out


def scene_outline(scene: Scene) -> list[np.ndarray]:
    """Polygons for the top view: the tank walls, or circles of cylinders."""
    shapes = []
    for prim in scene.primitives:
        if isinstance(prim, Room):
            lo, hi = prim.lo, prim.hi
            shapes.append(
                np.array(
                    [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [lo[0], lo[1]]]
                )
            )
        elif (
            type(prim).__name__ == "Cylinder" and abs(prim.frame[2, 2]) > 0.99 and prim.height > 1.0
        ):
            a = np.linspace(0, 2 * np.pi, 48)
            shapes.append(prim.base[:2] + prim.radius * np.stack([np.cos(a), np.sin(a)], -1))
    return shapes


def scenario_record(
    settings: Settings, scene: Scene, rig: StereoRig, renderer: Renderer, passes: Passes
) -> dict[str, Any]:
    k = rig.intrinsics
    cfg, spec = settings.config, settings.spec
    pass_info = {
        name: {
            "frames": int(len(stamps)),
            "first_stamp_ns": int(stamps[0]),
            "last_stamp_ns": int(stamps[-1]),
            "duration_s": round(motion.duration_s, 6),
            "rate_hz": pass_rate(motion, stamps),
        }
        for name, (motion, stamps) in passes.items()
    }
    light = renderer.lighting
    return {
        "generator": f"uwpose {__version__} (uwpose generate)",
        "software": {
            name: version(name) for name in ("numpy", "opencv-python-headless", "rosbags", "scipy")
        },
        "scenario": settings.scenario,
        "description": spec.description,
        "seed": settings.seed,
        "format": settings.format,
        "scene": settings.scene,
        "world_frame": scene.world_frame,
        "size": list(settings.size),
        "frames": dict(settings.frames),
        "frames_total": int(sum(settings.frames.values())),
        "passes": pass_info,
        "camera": {
            "model": "pinhole",
            "width": k.width,
            "height": k.height,
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
            "distortion": [0.0] * 5,
            "hfov_deg": spec.camera.hfov_deg,
            "rate_hz": spec.camera.rate_hz,
            "frame": "optical: x right, y down, z forward",
        },
        "baseline_m": settings.baseline,
        "T_lr": {"position": [settings.baseline, 0.0, 0.0], "quaternion": [1.0, 0.0, 0.0, 0.0]},
        "water": {
            "label": settings.water_label,
            **settings.water.as_dict(),
            "variation": settings.water_variation,
            "particle_load": particle_loads(settings),  # per block of each pass, x the preset's
        },
        "turbidity": settings.turbidity,
        "lighting": {
            "lamps": [
                {
                    "position": lamp.position.tolist(),
                    "axis": lamp.axis.tolist(),
                    "intensity": lamp.intensity.tolist(),
                    "exponent": lamp.exponent,
                }
                for lamp in light.lamps
            ],
            "ambient": asdict(scene.lighting.ambient),
            "caustic_strength": light.caustic_strength,
        },
        "sensor": {
            **cfg["sensor"],
            "exposure_used": renderer.sensor.exposure,
            "gain_used": renderer.sensor.gain,
        },
        "pose_convention": "T_wc camera-to-world, quaternion (w, x, y, z), w >= 0; "
        "pose of the left camera optical frame",
        "poses": (
            {
                "ingested": "measured: /tracking/camera_pose = true pose + tracking noise",
                "ground_truth": "exact: ground_truth/<pass>.csv at the image stamps",
                "pose_topic": cfg["pose_topic"],
                "tracking_noise": cfg["tracking_noise"],
            }
            if settings.format == "rosbag"
            else {"ingested": "exact: <pass>/mav0/state_groundtruth_estimate0 at the image stamps"}
        ),
        "markers": [
            {
                "id": m.id,
                "surface": m.part,
                "size": m.size,
                "corners_world": np.round(m.corners, 9).tolist(),
            }
            for m in scene.markers
        ],
        # The navigation sensors' settings (uwpose.synth.sensors); body frame = the IMU's.
        "sensors": cfg["sensors"],
        "trajectory": cfg["trajectory"],
        "jpeg_quality": spec.jpeg_quality if settings.format == "rosbag" else None,
    }
