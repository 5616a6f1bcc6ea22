<!--
  4-DOF desk arm in the spirit of the FFKSM printed robot, built from primitive geoms.

  Kinematics (metres, radians, every joint range ±90°):
    joint0  yaw   about world z through the origin          (turret)
    joint1  pitch about y through the origin, after the yaw (link1, 0.10 up +z)
    joint2  pitch at the top of link1                       (link2, 0.10)
    joint3  pitch at the top of link2                       (end_effector, 0.06, site "ee_tip" at its tip)
  At q = 0 the arm stands straight up and ee_tip is at (0, 0, 0.26).

  Appearance: matte black movable parts, a white static base below the origin, a white background
  (flat white skybox, no anti-aliasing, so the colour threshold and the segmentation agree pixel for
  pixel), no shadows. The ground plane exists only for collisions: it lives in geom group 3, which the
  default scene options do not draw, and it is fully transparent anyway.

  Camera "main" at (1, 0, 0) looks at the origin with world +z up in the image (image right = world +y),
  vertical field of view 42° (focal 130.25 px at 100x100).

  Damage variants (sim/damage.py) edit it like any robot file; ee_tip is the end-effector.
-->
<mujoco model="ffksm_arm">
  <compiler angle="radian"/>
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <statistic center="0 0 0" extent="1"/>

  <visual>
    <global offwidth="640" offheight="640" fovy="42"/>
    <quality offsamples="0" shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.55 0.55 0.55" specular="0 0 0" active="1"/>
    <map znear="0.05" zfar="5"/>
    <rgba haze="1 1 1 1" fog="1 1 1 1"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="flat" rgb1="1 1 1" rgb2="1 1 1" width="16" height="16"/>
    <material name="black" rgba="0.06 0.06 0.06 1" specular="0" shininess="0" reflectance="0"/>
    <material name="white" rgba="1 1 1 1" emission="0.3" specular="0" shininess="0" reflectance="0"/>
    <material name="invisible" rgba="1 1 1 0" specular="0" shininess="0" reflectance="0"/>
  </asset>

  <default>
    <default class="arm">
      <joint type="hinge" axis="0 1 0" range="-1.5707963267948966 1.5707963267948966" limited="true"
             damping="0.1" armature="0.01"/>
      <geom type="box" material="black" group="0" contype="1" conaffinity="1" density="1200"/>
      <site group="4" size="0.004" rgba="1 0 0 1"/>
      <default class="yaw">
        <joint axis="0 0 1"/>
      </default>
      <!-- A printed link: the XL330-M288 case's 26 x 34 mm face inside 2 mm walls, running joint to joint. -->
      <default class="link">
        <geom size="0.015 0.019 0.05"/>
      </default>
      <!-- A servo in its bracket, with horn and idler: 34 mm in the pitch plane, 44 mm along the axis, 40 mm tall. -->
      <default class="servo">
        <geom size="0.017 0.022 0.020"/>
      </default>
    </default>
    <default class="static">
      <geom material="white" group="0" contype="1" conaffinity="1"/>
    </default>
  </default>

  <worldbody>
    <camera name="main" pos="1 0 0" xyaxes="0 1 0 0 0 1" fovy="42"/>

    <!-- Collision-only floor, a little below the top of the base. -->
    <geom name="ground" type="plane" size="0 0 0.01" pos="0 0 -0.03" material="invisible" group="3"/>

    <body name="base">
      <geom name="base_geom" class="static" type="cylinder" size="0.045 0.0475" pos="0 0 -0.0725"/>
    </body>

    <body name="turret" childclass="arm">
      <joint name="joint0" class="yaw"/>
      <geom name="turret_geom" type="cylinder" size="0.022 0.007" pos="0 0 -0.017"/>
      <geom name="shoulder_servo" class="servo"/>

      <body name="link1">
        <joint name="joint1"/>
        <geom name="link1_geom" class="link" pos="0 0 0.05"/>
        <geom name="link1_servo" class="servo" pos="0 0 0.1"/>

        <body name="link2" pos="0 0 0.1">
          <joint name="joint2"/>
          <geom name="link2_geom" class="link" pos="0 0 0.05"/>
          <geom name="link2_servo" class="servo" pos="0 0 0.1"/>

          <body name="end_effector" pos="0 0 0.1">
            <joint name="joint3"/>
            <geom name="ee_geom" class="link" size="0.015 0.019 0.03" pos="0 0 0.03"/>
            <site name="ee_tip" pos="0 0 0.06"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
