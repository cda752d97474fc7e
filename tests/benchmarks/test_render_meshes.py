"""Decimated render meshes: file readers and writer, which meshes are replaced, physics untouched."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from framework.benchmarks.tabletop import render_meshes
from framework.benchmarks.tabletop.render_meshes import read_obj, read_stl, simplify_meshes_in_xml, write_stl

TETRA_VERTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float64)
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int64)


def _triangles(verts: np.ndarray, faces: np.ndarray) -> set:
    return {tuple(sorted(map(tuple, verts[f].round(6)))) for f in faces}


def test_binary_stl_round_trip_welds_corners():
    data = write_stl(TETRA_VERTS, TETRA_FACES)
    assert len(data) == 84 + 50 * 4  # the binary STL layout: header, count, 50 bytes a triangle
    verts, faces = read_stl(data, "tetra.stl")
    assert len(verts) == 4 and len(faces) == 4  # 12 corners welded to 4 vertices
    assert _triangles(verts, faces) == _triangles(TETRA_VERTS, TETRA_FACES)


def test_ascii_stl_and_obj_with_a_quad_and_relative_indices():
    ascii_stl = (
        "solid t\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0\n"
    )
    ascii_stl += "  endloop\n endfacet\nendsolid t\n"
    verts, faces = read_stl(ascii_stl.encode(), "t.stl")
    assert _triangles(verts, faces) == {((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0))}
    obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1 4//1\nf -4 -3 -1\n"
    verts, faces = read_obj(obj)
    assert faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 3]]  # the quad fanned, then -4 -3 -1 = 1 2 4
    with pytest.raises(ValueError, match=r"bad\.stl"):
        read_stl(b"not a mesh", "bad.stl")


def _sphere(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere with about 2 n^2 faces."""
    theta, phi = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, n, endpoint=False))
    verts = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    idx = np.arange(n * n).reshape(n, n)  # [phi, theta]
    faces = []
    for i in range(n):
        for j in range(n - 1):
            a, b, c, d = idx[i, j], idx[(i + 1) % n, j], idx[(i + 1) % n, j + 1], idx[i, j + 1]
            faces += [[a, b, c], [a, c, d]]
    return verts.reshape(-1, 3) * 0.05, np.array(faces)


def test_only_visual_meshes_are_decimated_and_the_physics_is_the_same(tmp_path: Path, monkeypatch):
    mujoco = pytest.importorskip("mujoco")
    monkeypatch.setenv("DCVLA_MESH_CACHE_DIR", str(tmp_path / "cache"))
    verts, faces = _sphere(80)  # 12640 faces, above MAX_FACES
    assert len(faces) > render_meshes.MAX_FACES
    for name in ("visual", "collision"):
        (tmp_path / f"{name}.stl").write_bytes(write_stl(verts, faces))
    xml = f"""<mujoco><asset>
      <mesh name="vis" file="{tmp_path / "visual.stl"}"/>
      <mesh name="col" file="{tmp_path / "collision.stl"}"/>
    </asset><default><default class="visual"><geom contype="0" conaffinity="0" group="1"/></default></default>
    <worldbody><body name="b" pos="0 0 1"><freejoint/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
      <geom type="mesh" mesh="vis" class="visual"/><geom type="mesh" mesh="col" group="0"/></body>
    </worldbody></mujoco>"""
    simple = simplify_meshes_in_xml(xml)
    before, after = mujoco.MjModel.from_xml_string(xml), mujoco.MjModel.from_xml_string(simple)
    target = max(render_meshes.MAX_FACES, int(render_meshes.KEEP_FRACTION * len(faces)))
    vis, col = after.mesh("vis").id, after.mesh("col").id
    assert after.mesh_facenum[vis] <= target < before.mesh_facenum[vis]  # the visual mesh is decimated
    assert after.mesh_facenum[col] == before.mesh_facenum[col]  # the colliding one is not
    np.testing.assert_array_equal(after.body_mass, before.body_mass)
    np.testing.assert_array_equal(after.body_inertia, before.body_inertia)
    # the decimated sphere keeps its size: every vertex within 10% of the radius
    radii = np.linalg.norm(
        after.mesh_vert[after.mesh_vertadr[vis] : after.mesh_vertadr[vis] + after.mesh_vertnum[vis]], axis=1
    )
    assert np.all(np.abs(radii - 0.05) < 0.005)
    assert simplify_meshes_in_xml(xml) == simple  # the second call reads the cache, same file
    assert len(list((tmp_path / "cache").iterdir())) == 1


def test_a_rendering_env_runs_the_same_physics_as_a_physics_only_one():
    pytest.importorskip("robosuite")
    from framework.benchmarks.tabletop.env import TabletopEnv
    from framework.benchmarks.tabletop.generate import rollout

    for robot in ("panda", "gr1"):
        plain = TabletopEnv("press_button", robot=robot, cameras=())
        drawn = TabletopEnv("press_button", robot=robot, cameras=("front",), image_size=32)
        a, b = rollout(plain, 0), rollout(drawn, 0)
        plain.close()
        drawn.close()
        np.testing.assert_array_equal(a.actions, b.actions)  # decimated visual meshes: same trajectory
        np.testing.assert_array_equal(a.states, b.states)
