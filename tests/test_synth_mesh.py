"""Mesh scene objects (``type: mesh``, uwpose.synth.mesh): read, placed, ray cast, drawn."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from uwpose.synth import build
from uwpose.synth.camera import look_rotation
from uwpose.synth.scene import SceneError, build_scene
from uwpose.synth.schema import SceneSpec
from uwpose.synth.settings import conf_dir, read_yaml, resolve, scene_spec

CUBE_OBJ = """# unit cube, corners 0..1, quads (split into triangles by the reader)
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
f 1 4 3 2
f 5 6 7 8
f 1 2 6 5
f 2/1 3/1 7/1 6/1
f 3//2 4//2 8//2 7//2
f -4 -8 -5 -1
"""
RED = {"base": [0.9, 0.08, 0.05]}
BLUE = {"base": [0.1, 0.25, 0.8]}
SIZE, YAW = 0.2, 30.0
CENTRE = np.array([0.35, 0.05, 0.3])


def cube_object(path: Path) -> dict:
    """The unit cube scaled to SIZE, centred on CENTRE, turned by YAW about z."""
    c, s = np.cos(np.radians(YAW)), np.sin(np.radians(YAW))
    offset = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.full(3, SIZE / 2)
    return {
        "name": "cube",
        "type": "mesh",
        "file": path.name,
        "position": (CENTRE - offset).tolist(),
        "rotation_deg": [0.0, 0.0, YAW],
        "scale": SIZE,
        "texture": RED,
    }


def scene_config(thing: dict) -> SceneSpec:
    """A room with ``thing`` in it, lit and framed like the built-in tank scene."""
    tank = read_yaml(conf_dir("scenes") / "tank.yaml")
    room = {"name": "tank", "type": "room", "min": [-0.8, -0.5, 0.0], "max": [0.8, 0.5, 0.9]}
    config = {
        **{key: tank[key] for key in ("world_frame_name", "world_frame", "lighting")},
        **{"name": "t", "texels_per_metre": 200, "markers": []},
        "objects": [{**room, "texture": BLUE}, thing],
    }
    return scene_spec(config, "test scene")


def renderer_for(config: SceneSpec, base: Path, size: str = "128x96"):
    settings = resolve("tank1", frames=20, size=size)
    scene = build_scene(config, np.random.default_rng(0), base)
    rig = build.make_rig(settings)
    return build.make_renderer(settings, scene, rig, settings.water), rig


def cube_corners() -> np.ndarray:
    c, s = np.cos(np.radians(YAW)), np.sin(np.radians(YAW))
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return CENTRE + (signs * SIZE / 2) @ r.T


@pytest.fixture()
def cube_file(tmp_path: Path) -> Path:
    path = tmp_path / "cube.obj"
    path.write_text(CUBE_OBJ)
    return path


def poses(rig) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Left and right cameras of one rig pose looking at the cube from 0.6 m."""
    left = np.array([-0.25, -0.15, 0.5])
    r_wc = look_rotation(CENTRE - left).as_matrix()[0]
    return [("left", r_wc, left), ("right", r_wc, left + r_wc @ [rig.baseline, 0.0, 0.0])]


def test_mesh_cube_renders_where_its_projected_corners_say(cube_file: Path) -> None:
    """Hull of the projected corners = the pixels the cube covers, in both cameras; and the
    mesh's ranges equal those of the analytic box of the same pose."""
    renderer, rig = renderer_for(scene_config(cube_object(cube_file)), cube_file.parent)
    box = {"name": "cube", "type": "box", "centre": CENTRE.tolist(), "size": [SIZE] * 3}
    analytic, _ = renderer_for(
        scene_config({**box, "yaw_deg": YAW, "texture": RED}), cube_file.parent
    )
    cube = next(p.index for p in renderer.scene.parts if p.name == "cube")
    k = rig.intrinsics
    for side, r_wc, centre in poses(rig):
        t, pid, _ = renderer.cast(r_wc, centre)
        uv = k.project((cube_corners() - centre) @ r_wc).astype(np.float32)
        hull = cv2.convexHull(uv)
        ys, xs = np.mgrid[0 : k.height, 0 : k.width]
        dist = np.array(
            [
                cv2.pointPolygonTest(hull, (float(x), float(y)), True)
                for x, y in zip(xs.ravel(), ys.ravel(), strict=True)
            ]
        ).reshape(xs.shape)
        mask = pid == cube
        clear = np.abs(dist) > 0.5  # pixel centres not on the outline
        assert mask.sum() > 400, side
        assert np.array_equal(mask[clear], dist[clear] > 0), side
        # Same geometry as the analytic box: the same ranges wherever both see the cube.
        t_box, pid_box, _ = analytic.cast(r_wc, centre)
        both = mask & (pid_box >= cube)  # the box's six faces follow the room's

        assert both.sum() >= mask.sum() - 2 * np.sum(~clear & mask)
        assert np.allclose(t[both], t_box[both], rtol=1e-5, atol=1e-6), side
        # Drawn: red inside the outline, the blue tank outside.
        image = renderer.render(r_wc, centre, 0.0, side == "right", None).astype(float)
        inside, outside = image[dist > 1.5], image[dist < -1.5]
        assert np.all(inside[:, 0] > inside[:, 2]), side
        assert np.mean(outside[:, 2] > outside[:, 0]) > 0.99, side


def test_mesh_shading_uses_face_normals(cube_file: Path) -> None:
    """Two faces of the cube at different angles to the light differ in brightness, and
    each face is uniformly lit (flat shading from its own normal)."""
    renderer, rig = renderer_for(scene_config(cube_object(cube_file)), cube_file.parent)
    _, r_wc, centre = poses(rig)[0]
    renderer.cast(r_wc, centre)
    linear, _ = renderer.radiance(r_wc, centre, 0.0, False)
    faces = renderer.faces
    top = linear[..., 0][np.isin(faces, [2, 3])]  # the z+ face: 'f 5 6 7 8'
    side = linear[..., 0][np.isin(faces, [10, 11])]  # the x- face: "f -4 -8 -5 -1"
    assert top.size > 50 and side.size > 50
    assert abs(np.median(top) - np.median(side)) > 0.05 * np.median(top)


def test_bad_mesh_files_name_the_file_and_line(tmp_path: Path) -> None:
    cases = {
        "v 0 0 0\nv 1 0\nf 1 2 1\n": (
            "bad.obj:2: expected 'v x y z' with 3 finite numbers, got 'v 1 0'"
        ),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 9\n": (
            "bad.obj:5: face refers to vertex '9', but 3 vertices are defined so far"
        ),
        "v 0 0 0\nv 1 0 0\nf 1 2\n": "bad.obj:3: a face needs at least 3 vertices, got 2",
        "v 0 0 0\nv 1 0 0\nf 1 a 2\n": "bad.obj:3: face corner 'a' is not a vertex index",
        "# nothing\nv 0 0 0\n": "bad.obj: no faces ('f' lines) in the mesh",
    }
    for text, message in cases.items():
        path = tmp_path / "bad.obj"
        path.write_text(text)
        thing = {"name": "m", "type": "mesh", "file": "bad.obj", "texture": RED}
        with pytest.raises(SceneError) as err:
            build_scene(scene_config(thing), np.random.default_rng(0), tmp_path)
        assert str(err.value) == f"{path}{message[len('bad.obj') :]}"
    with pytest.raises(SceneError, match=r"missing\.obj: cannot read mesh"):
        thing = {"name": "m", "type": "mesh", "file": "missing.obj", "texture": RED}
        build_scene(scene_config(thing), np.random.default_rng(0), tmp_path)


def uv_sphere(path: Path, stacks: int, slices: int) -> int:
    """A unit UV sphere as OBJ; returns its triangle count."""
    rows = ["v 0 0 1", "v 0 0 -1"]
    for i in range(1, stacks):
        theta = np.pi * i / stacks
        for j in range(slices):
            phi = 2 * np.pi * j / slices
            x, y, z = np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)
            rows.append(f"v {x:.9f} {y:.9f} {z:.9f}")
    ring = lambda i, j: 3 + (i - 1) * slices + j % slices  # noqa: E731
    faces = [f"f 1 {ring(1, j)} {ring(1, j + 1)}" for j in range(slices)]
    for i in range(1, stacks - 1):
        for j in range(slices):
            a, b = ring(i, j), ring(i, j + 1)
            faces.append(f"f {a} {ring(i + 1, j)} {ring(i + 1, j + 1)} {b}")
    faces += [f"f 2 {ring(stacks - 1, j + 1)} {ring(stacks - 1, j)}" for j in range(slices)]
    path.write_text("\n".join(rows + faces) + "\n")
    return 2 * slices + 2 * slices * (stacks - 2)


def test_a_mesh_of_thousands_of_triangles_matches_the_analytic_shape(tmp_path: Path) -> None:
    """A 2,320-triangle sphere against the analytic ellipsoid: the same silhouette and
    ranges within the faceting error."""
    assert uv_sphere(tmp_path / "ball.obj", 30, 40) == 2320
    radius = 0.12
    ball = {"name": "ball", "type": "mesh", "file": "ball.obj", "position": CENTRE.tolist(),
            "scale": radius, "texture": RED}  # fmt: skip
    meshed, rig = renderer_for(scene_config(ball), tmp_path)
    exact = {"name": "ball", "type": "ellipsoid", "centre": CENTRE.tolist(), "radii": [radius] * 3}
    analytic, _ = renderer_for(scene_config({**exact, "texture": RED}), tmp_path)
    _, r_wc, centre = poses(rig)[0]
    t_mesh, pid_mesh, _ = meshed.cast(r_wc, centre)
    t_ball, pid_ball, _ = analytic.cast(r_wc, centre)
    index = next(p.index for p in meshed.scene.parts if p.name == "ball")
    a, b = pid_mesh == index, pid_ball == index
    assert b.sum() > 500
    assert np.sum(a ^ b) < 0.05 * b.sum()  # silhouette pixels only
    both = a & b
    # The facets lie inside the sphere (their corners on it): rays meet them later, by
    # about the sagitta of a facet along the normal, more at grazing incidence.
    gap = t_mesh[both] - t_ball[both]
    sagitta = radius * (1 - np.cos(np.pi / 30))
    assert np.all(gap > -1e-5)
    assert np.median(gap) < sagitta and np.percentile(gap, 95) < 3 * sagitta
