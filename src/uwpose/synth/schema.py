"""Schemas of the generator's config files: types only, no defaults.

``conf/scenarios/_base.yaml`` holds every scenario default (a scenario file overrides
it), each ``conf/water/<name>.yaml`` is a complete preset; the meaning of each key is
documented where its value is set, in those files. ``uwpose.synth.strict`` loads a file
into these classes and refuses unknown keys, missing keys and wrong types.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Splits:
    train: float
    val: float
    test: float
    unexplored: float


@dataclass(frozen=True)
class TrainWater:
    levels: int  # particle loads of the training session's dives
    blocks: int  # runs of consecutive training frames cycling through them


@dataclass(frozen=True)
class Camera:
    hfov_deg: float
    rate_hz: float
    start_time_s: float
    pass_gap_s: float


@dataclass(frozen=True)
class LampSpec:
    position: Vec3
    axis: Vec3
    intensity: Vec3
    exponent: int


@dataclass(frozen=True)
class Rig:
    baseline_m: float
    lamp_gain: float
    lamps: list[LampSpec]


@dataclass(frozen=True)
class SensorSpec:
    exposure: float | Literal["auto"]
    exposure_percentile: float
    exposure_target: float
    shot_noise: float
    read_noise: float
    gamma: float
    highlight_knee: float
    gain_reference: str | None  # null: all exposure is photons (no gain)
    forward_scatter_angle: float


@dataclass(frozen=True)
class RenderSpec:
    subsample: int | None  # null: the renderer picks by image width


@dataclass(frozen=True)
class Png:
    compression: int
    filter: str
    strategy: str


@dataclass(frozen=True)
class Preview:
    frames_per_pass: int
    tile_width: int
    waters: list[str]


@dataclass(frozen=True)
class PoseTopic:
    rate_hz: float
    offset_s: float
    margin_s: float
    jitter_s: float


@dataclass(frozen=True)
class TrackingNoise:
    position_m: float
    rotation_deg: float


@dataclass(frozen=True)
class Extrinsic:
    position: Vec3  # m, in the parent frame
    quaternion: tuple[float, float, float, float]  # w, x, y, z: child axes into the parent


@dataclass(frozen=True)
class ImuSpec:
    rate_hz: float
    gyro_noise_density: float  # rad/s/sqrt(Hz)
    gyro_random_walk: float  # rad/s^2/sqrt(Hz)
    gyro_bias_std: float  # rad/s, turn-on bias per pass
    accel_noise_density: float  # m/s^2/sqrt(Hz)
    accel_random_walk: float  # m/s^3/sqrt(Hz)
    accel_bias_std: float  # m/s^2


@dataclass(frozen=True)
class DepthSpec:
    rate_hz: float
    frame_id: str
    noise_m: float  # pressure noise, in metres of water
    water_density: float  # kg/m^3
    surface_pressure_pa: float
    position: Vec3  # pressure port in the body frame


@dataclass(frozen=True)
class DvlDropouts:
    start_probability: float  # per ping
    mean_pings: float  # mean length of a dropout


@dataclass(frozen=True)
class DvlSpec:
    rate_hz: float
    frame_id: str
    noise_mps: float
    dropouts: DvlDropouts
    T_body_dvl: Extrinsic


@dataclass(frozen=True)
class SensorsSpec:
    body_frame: str
    gravity_mps2: float
    T_body_camera: Extrinsic
    imu: ImuSpec
    depth: DepthSpec
    dvl: DvlSpec


@dataclass(frozen=True)
class WobbleSpec:
    position_m: float
    angle_deg: float
    band_hz: Vec2


@dataclass(frozen=True)
class SpiralPass:
    z: Vec2
    turns: float
    phase_deg: float
    radius_scale: float
    clockwise: bool


@dataclass(frozen=True)
class Spiral:
    kind: Literal["spiral"]
    centre: Vec2
    radii: Vec2
    pitch_deg: float
    max_speed_mps: float
    max_turn_rate_dps: float
    max_accel_mps2: float
    max_angular_accel_dps2: float
    wobble: WobbleSpec
    passes: dict[str, SpiralPass]


@dataclass(frozen=True)
class Region:
    x: Vec2
    y: Vec2
    z: Vec2


@dataclass(frozen=True)
class LawnmowerPass:
    lanes: int
    lane_offset: float
    layers: list[float]


@dataclass(frozen=True)
class Lawnmower:
    kind: Literal["lawnmower"]
    region: Region
    lane_axis: Literal["x", "y"]
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    max_speed_mps: float
    max_turn_rate_dps: float
    max_accel_mps2: float
    max_angular_accel_dps2: float
    wobble: WobbleSpec
    passes: dict[str, LawnmowerPass]


@dataclass(frozen=True)
class SweepPass:
    yaw: Vec2
    pitch: Vec2
    roll: Vec2
    cycles: float
    phase: float
    points: list[Vec3] | None  # null: the trajectory's stations


@dataclass(frozen=True)
class Sweeps:
    kind: Literal["sweeps"]
    points: list[Vec3]
    heading_deg: float
    transit_fraction: float
    max_speed_mps: float
    max_turn_rate_dps: float
    max_accel_mps2: float
    max_angular_accel_dps2: float
    wobble: WobbleSpec
    passes: dict[str, SweepPass]


Trajectory = Spiral | Lawnmower | Sweeps


@dataclass(frozen=True)
class Scenario:
    """A scenario file merged over the file it inherits (``_base``)."""

    inherit: str | None
    description: str
    scene: str
    format: Literal["rosbag", "euroc"]
    frames: int
    size: tuple[int, int]
    seed: int
    water: str
    turbidity_range: tuple[str, str]
    water_variation: float
    train_water: TrainWater
    splits: Splits
    min_frames_per_pass: int
    camera: Camera
    rig: Rig
    sensor: SensorSpec
    render: RenderSpec
    texture_filter_range_m: float
    jpeg_quality: int
    png: Png
    preview: Preview
    pose_topic: PoseTopic
    tracking_noise: TrackingNoise
    sensors: SensorsSpec
    trajectory: Trajectory


@dataclass(frozen=True)
class WaterSpec:
    name: str
    description: str
    a: Vec3
    b: Vec3
    g: float
    backscatter_retained: float
    particles_per_m3: float
    beta_D: Vec3 | None  # noqa: N815  (null: a + b)
    beta_B: Vec3 | None  # noqa: N815  (null: a + backscatter_retained * b)


# ----------------------------------------------------------------------------- scenes
# conf/scenes/_base.yaml holds the defaults of every object type, face, texture and
# layer kind; a scene file's items are merged over them (uwpose.synth.scene).


@dataclass(frozen=True)
class Solid:
    kind: Literal["solid"]
    colour: Vec3


@dataclass(frozen=True)
class Gradient:
    kind: Literal["gradient"]
    colours: list[Vec3]
    axis: Literal["u", "v"]
    opacity: float


@dataclass(frozen=True)
class Mosaic:
    kind: Literal["mosaic"]
    palette: list[Vec3]
    tile: float | Vec2
    stagger: float
    jitter: float
    opacity: float
    grout: float
    grout_colour: Vec3


@dataclass(frozen=True)
class Noise:
    kind: Literal["noise"]
    scale: float
    octaves: int
    amplitude: float
    colour: Vec3 | None  # null: brightness noise; a colour: blend towards it


@dataclass(frozen=True)
class Blobs:
    kind: Literal["blobs"]
    palette: list[Vec3]
    count: int
    radius: Vec2
    roughness: float
    opacity: float


@dataclass(frozen=True)
class Shapes:
    kind: Literal["shapes"]
    palette: list[Vec3]
    count: int
    size: Vec2
    opacity: float


@dataclass(frozen=True)
class Stripes:
    kind: Literal["stripes"]
    axis: Literal["u", "v"]
    period: float
    width: float | None  # null: half the period
    warp: float
    warp_scale: float | None  # null: three periods
    random_phase: bool
    opacity: float
    colour: Vec3 | None  # one of colour, palette
    palette: list[Vec3] | None


@dataclass(frozen=True)
class Spots:
    kind: Literal["spots"]
    palette: list[Vec3]
    density: float
    radius: Vec2
    opacity: float


Layer = Solid | Gradient | Mosaic | Noise | Blobs | Shapes | Stripes | Spots


@dataclass(frozen=True)
class Texture:
    base: Vec3
    layers: list[Layer]


@dataclass(frozen=True)
class Face:
    texture: Texture | None  # null: the object's
    emission: float
    caustics: bool
    texels_per_metre: float | None  # null: the object's


@dataclass(frozen=True)
class RoomFaces:
    wall_xneg: Face
    wall_xpos: Face
    wall_yneg: Face
    wall_ypos: Face
    floor: Face
    ceiling: Face


@dataclass(frozen=True)
class BoxFaces:
    xneg: Face
    xpos: Face
    yneg: Face
    ypos: Face
    zneg: Face
    zpos: Face


@dataclass(frozen=True)
class Room:
    type: Literal["room"]
    name: str
    min: Vec3
    max: Vec3
    texture: Texture | None  # null: each face sets its own
    texels_per_metre: float | None  # null: the scene's
    faces: RoomFaces


@dataclass(frozen=True)
class Box:
    type: Literal["box"]
    name: str
    centre: Vec3
    size: Vec3
    yaw_deg: float
    texture: Texture | None
    texels_per_metre: float | None
    faces: BoxFaces


@dataclass(frozen=True)
class Rect:
    type: Literal["rect"]
    name: str
    origin: Vec3
    u: Vec3
    v: Vec3
    texture: Texture
    emission: float
    caustics: bool
    texels_per_metre: float | None


@dataclass(frozen=True)
class CylinderFace:
    texture: Texture


@dataclass(frozen=True)
class CylinderFaces:
    side: CylinderFace | None
    caps: CylinderFace | None  # null: the side's texture


@dataclass(frozen=True)
class Cylinder:
    type: Literal["cylinder"]
    name: str
    base: Vec3
    axis: Vec3
    radius: float
    height: float
    caps: bool
    texture: Texture | None
    texels_per_metre: float | None
    faces: CylinderFaces


@dataclass(frozen=True)
class Ellipsoid:
    type: Literal["ellipsoid"]
    name: str
    centre: Vec3
    radii: Vec3
    yaw_deg: float
    texture: Texture
    caustics: bool
    texels_per_metre: float | None


@dataclass(frozen=True)
class MeshSpec:
    type: Literal["mesh"]
    name: str
    file: str
    position: Vec3
    rotation_deg: Vec3
    scale: float | Vec3
    texture: Texture
    caustics: bool
    texels_per_metre: float | None


SceneObject = Room | Box | Rect | Cylinder | Ellipsoid | MeshSpec


@dataclass(frozen=True)
class MarkerSpec:
    id: int
    surface: str
    centre: Vec2
    size: float


@dataclass(frozen=True)
class Ambient:
    colour: Vec3
    irradiance: float
    from_above: float
    surface_z: float
    veil_gain: float


@dataclass(frozen=True)
class Caustics:
    strength: float
    period_m: float
    speed_mps: float


@dataclass(frozen=True)
class LightingSpec:
    ambient: Ambient
    caustics: Caustics
    emission_colour: Vec3


@dataclass(frozen=True)
class SceneSpec:
    name: str
    world_frame_name: str
    world_frame: str
    texels_per_metre: float
    lighting: LightingSpec
    objects: list[SceneObject]
    markers: list[MarkerSpec]
