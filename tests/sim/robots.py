"""Small robot files for tests, written on the fly: a 2-DOF arm as URDF and as MJCF (the same arm), a 6-DOF
MJCF, a URDF whose meshes are binary STLs behind ``package://`` URIs and whose joints are ``continuous``, and an
arm whose first joint is a pitch."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.stl import write_box_stl as write_box

INERTIAL = ('<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/>'
            "</inertial>")


def write_box_stl(path: Path, half: tuple[float, float, float], offset=(0.0, 0.0, 0.0)) -> Path:
    """A binary STL of an axis-aligned box (half sizes, metres) centred at ``offset``."""
    centre, half = np.asarray(offset, float), np.asarray(half, float)
    return write_box(path, centre - half, centre + half)



def two_dof_urdf(path: Path) -> Path:
    """Base cylinder below the origin; a yaw joint and a pitch joint through the origin; two box links."""
    path.write_text(f"""<robot name="two">
  <link name="base"><visual><origin xyz="0 0 -0.07"/><geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </visual><collision><origin xyz="0 0 -0.07"/><geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </collision></link>
  <link name="turret">{INERTIAL}<visual><geometry><box size="0.034 0.044 0.04"/></geometry></visual>
    <collision><geometry><box size="0.034 0.044 0.04"/></geometry></collision></link>
  <link name="arm">{INERTIAL}<visual><origin xyz="0 0 0.08"/><geometry><box size="0.03 0.038 0.16"/></geometry>
    </visual><collision><origin xyz="0 0 0.08"/><geometry><box size="0.03 0.038 0.16"/></geometry></collision></link>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="turret"/><axis xyz="0 0 1"/>
    <limit lower="-1.5707963" upper="1.5707963" effort="1" velocity="1"/></joint>
  <joint name="pitch" type="revolute"><parent link="turret"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit lower="-1.5707963" upper="1.5707963" effort="1" velocity="1"/></joint>
</robot>""")
    return path


def two_dof_mjcf(path: Path) -> Path:
    """The arm of :func:`two_dof_urdf` written as MJCF."""
    path.write_text("""<mujoco model="two">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base"><geom type="cylinder" size="0.045 0.045" pos="0 0 -0.07"/>
      <body name="turret"><joint name="yaw" axis="0 0 1" range="-1.5707963 1.5707963" limited="true"/>
        <geom type="box" size="0.017 0.022 0.02"/>
        <body name="arm"><joint name="pitch" axis="0 1 0" range="-1.5707963 1.5707963" limited="true"/>
          <geom type="box" size="0.015 0.019 0.08" pos="0 0 0.08"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>""")
    return path


def six_dof_mjcf(path: Path) -> Path:
    """Yaw, pitch (through the origin), pitch, roll, pitch, roll: capsule links on a box base."""
    path.write_text("""<mujoco model="six">
  <compiler angle="radian"/>
  <default><joint range="-1.2 1.2" limited="true"/><geom type="capsule" size="0.012"/></default>
  <worldbody>
    <body name="base" pos="0 0 0"><geom type="box" size="0.05 0.05 0.02" pos="0 0 -0.05"/>
      <body name="l1"><joint name="j1" axis="0 0 1"/><geom type="sphere" size="0.02"/>
        <body name="l2"><joint name="j2" axis="0 1 0"/><geom fromto="0 0 0 0 0 0.09"/>
          <body name="l3" pos="0 0 0.09"><joint name="j3" axis="0 1 0"/><geom fromto="0 0 0 0 0 0.07"/>
            <body name="l4" pos="0 0 0.07"><joint name="j4" axis="0 0 1"/><geom fromto="0 0 0 0 0 0.04"/>
              <body name="l5" pos="0 0 0.04"><joint name="j5" axis="0 1 0"/><geom fromto="0 0 0 0 0 0.03"/>
                <body name="l6" pos="0 0 0.03"><joint name="j6" axis="0 0 1"/>
                  <geom type="box" size="0.02 0.005 0.01" pos="0 0 0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>""")
    return path


def package_urdf(root: Path) -> Path:
    """A ROS-style workspace: ``root/src/toy_arm/{urdf/toy.urdf, meshes/*.stl}``; meshes named
    ``package://toy_arm/meshes/...`` (in millimetres, scaled by 0.001); both joints ``continuous``; the arm
    mounted 0.3 m up on a fixed pedestal (the shoulder is not at the file's origin)."""
    pkg = root / "src" / "toy_arm"
    write_box_stl(pkg / "meshes" / "pedestal.stl", (120.0, 120.0, 150.0), (0.0, 0.0, 150.0))
    write_box_stl(pkg / "meshes" / "link.stl", (15.0, 19.0, 60.0), (0.0, 0.0, 60.0))
    write_box_stl(pkg / "meshes" / "tool.stl", (15.0, 15.0, 30.0), (0.0, 0.0, 30.0))
    mesh = 'scale="0.001 0.001 0.001"'
    urdf = pkg / "urdf" / "toy.urdf"
    urdf.parent.mkdir(parents=True, exist_ok=True)
    urdf.write_text(f"""<robot name="toy">
  <link name="world_base"><visual><geometry><mesh filename="package://toy_arm/meshes/pedestal.stl" {mesh}/>
    </geometry></visual><collision><geometry><mesh filename="package://toy_arm/meshes/pedestal.stl" {mesh}/>
    </geometry></collision></link>
  <link name="shoulder">{INERTIAL}</link>
  <link name="upper">{INERTIAL}<visual><geometry><mesh filename="package://toy_arm/meshes/link.stl" {mesh}/>
    </geometry></visual><collision><geometry><mesh filename="package://toy_arm/meshes/link.stl" {mesh}/>
    </geometry></collision></link>
  <link name="tool">{INERTIAL}<visual><geometry><mesh filename="package://toy_arm/meshes/tool.stl" {mesh}/>
    </geometry></visual><collision><geometry><mesh filename="package://toy_arm/meshes/tool.stl" {mesh}/>
    </geometry></collision></link>
  <link name="tip"/>
  <joint name="turn" type="continuous"><parent link="world_base"/><child link="shoulder"/>
    <origin xyz="0 0 0.33"/><axis xyz="0 0 1"/></joint>
  <joint name="lift" type="continuous"><parent link="shoulder"/><child link="upper"/><axis xyz="0 1 0"/></joint>
  <joint name="wrist" type="revolute"><parent link="upper"/><child link="tool"/><origin xyz="0 0 0.12"/>
    <axis xyz="0 1 0"/><limit lower="-2.0" upper="2.0" effort="1" velocity="1"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="tool"/><child link="tip"/><origin xyz="0 0 0.06"/></joint>
</robot>""")
    return urdf


def pitch_first_mjcf(path: Path) -> Path:
    """An arm whose first joint is a pitch (about y), then a yaw and a pitch."""
    path.write_text("""<mujoco model="pitchfirst">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base"><geom type="box" size="0.03 0.03 0.02" pos="0 0 -0.05"/>
      <body name="a"><joint name="p" axis="0 1 0" range="-1 1" limited="true"/>
        <geom type="box" size="0.015 0.015 0.05" pos="0 0 0.05"/>
        <body name="b" pos="0 0 0.1"><joint name="y" axis="0 0 1" range="-1 1" limited="true"/>
          <geom type="box" size="0.015 0.015 0.04" pos="0 0 0.04"/>
          <body name="c" pos="0 0 0.08"><joint name="p2" axis="0 1 0" range="-1 1" limited="true"/>
            <geom type="box" size="0.01 0.01 0.03" pos="0 0 0.03"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>""")
    return path
