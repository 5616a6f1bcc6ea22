"""ASCII and binary STL meshes in robot files: the same mesh renders the same masks; a corrupt one fails on one
line naming the file (``sim.stl``)."""

import shutil

import numpy as np
import pytest

import sim  # noqa: F401
from sim import ArmSimulator
from sim.robot import RobotOptions
from sim.robot_files import robot_file_text
from sim.stl import binary_stl_bytes, loadable_stl, read_stl
from tests.sim.robots import package_urdf, write_box_stl

LIMITS = [[-1.6, 1.6], [-1.6, 1.6], None]
POSES = [[0.0, 0.0, 0.0], [0.4, -0.6, 0.9], [-1.1, 0.8, -0.5]]


def ascii_stl(triangles: np.ndarray, name: str = "part") -> str:
    """An ASCII STL of float32 ``triangles`` (T, 3, 3), every coordinate written so that it reads back exactly."""
    lines = [f"solid {name}"]
    for t in np.asarray(triangles, np.float32):
        n = np.cross(t[1] - t[0], t[2] - t[0])
        lines += [f"  facet normal {n[0]:e} {n[1]:e} {n[2]:e}", "    outer loop"]
        lines += [f"      vertex {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in t]
        lines += ["    endloop", "  endfacet"]
    return "\n".join([*lines, f"endsolid {name}", ""])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SELFMODEL_MESH_CACHE", str(tmp_path / "mesh-cache"))
    return tmp_path / "mesh-cache"


def test_ascii_and_binary_stl_of_the_same_meshes_render_identical_masks(tmp_path, cache):
    binary = package_urdf(tmp_path / "bin")
    shutil.copytree(tmp_path / "bin", tmp_path / "asc")
    text = tmp_path / "asc" / binary.relative_to(tmp_path / "bin")
    for stl in sorted((tmp_path / "asc").rglob("*.stl")):
        stl.write_text(ascii_stl(read_stl(stl), stl.stem))
        assert stl.read_bytes().startswith(b"solid ")
        np.testing.assert_array_equal(read_stl(stl), read_stl(tmp_path / "bin" / stl.relative_to(tmp_path / "asc")))
    a = ArmSimulator(robot=RobotOptions(path=str(binary), joint_limits=LIMITS, mask_base=True), resolution=64)
    b = ArmSimulator(robot=RobotOptions(path=str(text), joint_limits=LIMITS, mask_base=True), resolution=64)
    assert len(list(cache.glob("*.stl"))) == 3  # one binary copy per ASCII mesh, the robot's folder untouched
    for q in POSES:
        ra, rb = a.render(q), b.render(q)
        assert ra.robot_mask.sum() > 30 and ra.base_mask.sum() > 30
        np.testing.assert_array_equal(ra.robot_mask, rb.robot_mask)
        np.testing.assert_array_equal(ra.base_mask, rb.base_mask)
        np.testing.assert_allclose(a.end_effector(q), b.end_effector(q), atol=1e-7)


def test_ascii_stl_in_an_mjcf_keeps_the_mesh_name_its_geoms_use(tmp_path, cache):
    tris = read_stl(write_box_stl(tmp_path / "box.stl", (0.02, 0.02, 0.06), (0.0, 0.0, 0.06)))
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "link.stl").write_text(ascii_stl(tris))
    (tmp_path / "arm.xml").write_text("""<mujoco><compiler angle="radian" meshdir="meshes"/>
  <asset><mesh file="link.stl"/></asset>
  <worldbody><body name="base"><geom type="box" size="0.04 0.04 0.02" pos="0 0 -0.05"/>
    <body name="a"><joint name="yaw" axis="0 0 1" range="-1 1" limited="true"/><geom size="0.015"/>
      <body name="b"><joint name="pitch" axis="0 1 0" range="-1 1" limited="true"/>
        <geom type="mesh" mesh="link"/></body></body></body></worldbody></mujoco>""")
    arm = ArmSimulator(robot=RobotOptions(path=str(tmp_path / "arm.xml")), resolution=48)
    assert arm.render([0.2, 0.5]).robot_mask.sum() > 20
    # the binary copy is the exact binary STL of the parsed triangles
    np.testing.assert_array_equal(read_stl(loadable_stl(tmp_path / "meshes" / "link.stl")), tris)
    assert loadable_stl(tmp_path / "box.stl") == tmp_path / "box.stl"  # a binary STL is used as it is
    assert binary_stl_bytes(tris)[84:] == (tmp_path / "box.stl").read_bytes()[84:]


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"\0" * 80 + b"\x0c\0\0\0" + b"\0" * 100, "neither a complete binary STL"),  # truncated binary
        (b"solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0\n", r"line 4: a vertex needs 3 numbers"),
        (b"solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n  endloop\n",
         "a facet has 2 vertices"),
        (b"solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0\n",
         "truncated: no 'endsolid'"),
        (b"hello world, not a mesh at all", "starts with 'solid'"),
    ],
)
def test_corrupt_stl_fails_with_one_line_naming_the_file(tmp_path, cache, content, expected):
    package_urdf(tmp_path)
    bad = tmp_path / "src" / "toy_arm" / "meshes" / "link.stl"
    bad.write_bytes(content)
    with pytest.raises(ValueError, match=expected) as info:
        robot_file_text(tmp_path / "src" / "toy_arm" / "urdf" / "toy.urdf")
    message = str(info.value)
    assert "\n" not in message and str(bad) in message
