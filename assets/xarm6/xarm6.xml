<!--
  xArm6-style 6-DoF arm, authored by this project from the public kinematic parameters of the
  UFactory xArm6 (joint origins and limits as in UFactory's published description; link masses
  rounded from it). Geometry is simple primitives so it renders fast; the arm links are
  visual-only (contype/conaffinity 0): only a tool attached at the flange touches the world.
  Joint frames follow the URDF: every joint turns about its body's local z axis.
  The flange frame of link6 has z pointing out of the tool flange.
-->
<mujoco model="xarm6">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="xarm6">
      <joint damping="2" armature="0.1" frictionloss="0"/>
      <geom type="capsule" contype="0" conaffinity="0" group="2" rgba="0.92 0.92 0.92 1" density="0"/>
      <position kp="6000" dampratio="1" forcerange="-300 300"/>
      <default class="xarm6_wrist">
        <joint damping="0.5" armature="0.05"/>
        <position kp="1500" dampratio="1" forcerange="-100 100"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link_base" childclass="xarm6">
      <geom type="cylinder" size="0.06 0.0635" pos="0 0 0.0635" mass="2.7" rgba="0.85 0.85 0.85 1"/>
      <body name="link1" pos="0 0 0.267">
        <joint name="joint1" range="-6.2832 6.2832"/>
        <geom size="0.048" fromto="0 0 -0.14 0 0 0.02" mass="2.3"/>
        <body name="link2" quat="0.70710678 -0.70710678 0 0">
          <joint name="joint2" range="-2.059 2.0944"/>
          <geom size="0.045" fromto="0 0 -0.05 0 0 0.05" mass="0.4" rgba="0.75 0.75 0.75 1"/>
          <geom size="0.04" fromto="0 0 0 0.0535 -0.2845 0" mass="1.8"/>
          <body name="link3" pos="0.0535 -0.2845 0">
            <joint name="joint3" range="-3.927 0.19198"/>
            <geom size="0.042" fromto="0 0 -0.045 0 0 0.045" mass="0.5" rgba="0.75 0.75 0.75 1"/>
            <geom size="0.035" fromto="0 0 0 0.0775 0.06 0" mass="0.5"/>
            <body name="link4" pos="0.0775 0.3425 0" quat="0.70710678 -0.70710678 0 0">
              <joint name="joint4" range="-6.2832 6.2832"/>
              <geom size="0.034" fromto="0 0 -0.28 0 0 0.0" mass="1.32"/>
              <body name="link5" quat="0.70710678 0.70710678 0 0">
                <joint name="joint5" class="xarm6_wrist" range="-1.69297 3.14159"/>
                <geom size="0.036" fromto="0 0 -0.04 0 0 0.04" mass="0.8" rgba="0.75 0.75 0.75 1"/>
                <geom size="0.03" fromto="0 0 0 0.076 0.0 0" mass="0.53"/>
                <body name="link6" pos="0.076 0.097 0" quat="0.70710678 -0.70710678 0 0">
                  <joint name="joint6" class="xarm6_wrist" range="-6.2832 6.2832"/>
                  <geom type="cylinder" size="0.032 0.0125" pos="0 0 -0.0125" mass="0.17" rgba="0.3 0.3 0.3 1"/>
                  <site name="flange" pos="0 0 0" size="0.005" group="5"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="joint1" joint="joint1" class="xarm6"/>
    <position name="joint2" joint="joint2" class="xarm6"/>
    <position name="joint3" joint="joint3" class="xarm6"/>
    <position name="joint4" joint="joint4" class="xarm6_wrist"/>
    <position name="joint5" joint="joint5" class="xarm6_wrist"/>
    <position name="joint6" joint="joint6" class="xarm6_wrist"/>
  </actuator>
</mujoco>
