<!--
  UR5e-style 6-DoF arm, authored by this project from Universal Robots' published UR5e
  kinematic parameters (standard DH: d1=0.1625, a2=-0.425, a3=-0.3922, d4=0.1333, d5=0.0997,
  d6=0.0996; alpha = pi/2, 0, 0, pi/2, -pi/2, 0) and rounded link masses. No meshes: the links
  are simple capsules/cylinders, visual only (contype/conaffinity 0, group 2), so only a tool
  attached at the flange touches the world.

  Every body frame is the DH frame of the joint it carries (joint i turns about its body's z),
  so the child offsets are DH's Tz(d) Tx(a) Rx(alpha). The `flange` site is DH frame 6: its z
  axis points out of the tool flange. The base body is the DH base frame, which is the ROS
  `base_link` turned 180 deg about z (what CLIPort's fixed joints do), plus a small extra yaw
  (see sandbox/robots/ur5e.py) so that CLIPort's homej puts the tool tip where CLIPort's does.
  The lateral offsets of the real links (shoulder 0.138, elbow -0.131) are drawn, not modelled:
  DH folds them into d4. Servos: position actuators, critically damped (dampratio 1), kp 20000
  on the big joints and 4000 on the wrist, so the tool lags ~2.5 mm at 0.1 m/s.
-->
<mujoco model="ur5e">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="ur5e">
      <joint damping="2" armature="0.1" frictionloss="0" range="-6.2832 6.2832"/>
      <geom type="capsule" contype="0" conaffinity="0" group="2" rgba="0.49 0.678 0.8 1" density="0"/>
      <position kp="20000" dampratio="1" forcerange="-330 330" inheritrange="1"/>
      <default class="ur5e_wrist">
        <joint damping="0.5" armature="0.05"/>
        <position kp="4000" dampratio="1" forcerange="-56 56" inheritrange="1"/>
      </default>
      <default class="ur5e_grey">
        <geom rgba="0.82 0.82 0.82 1"/>
      </default>
      <default class="ur5e_dark">
        <geom type="cylinder" rgba="0.12 0.12 0.12 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="ur5e" quat="0.99975310 0 0 -0.02222018">
      <geom class="ur5e_dark" size="0.075 0.045" pos="0 0 0.045" mass="4.0"/>
      <body name="shoulder_link">
        <joint name="shoulder_pan"/>
        <geom size="0.06" fromto="0 0 0.09 0 0 0.1625" mass="3.7"/>
        <body name="upper_arm_link" pos="0 0 0.1625" quat="0.70710678 0.70710678 0 0">
          <joint name="shoulder_lift"/>
          <geom size="0.06" fromto="0 0 -0.06 0 0 0.19"/>
          <geom class="ur5e_grey" size="0.05" fromto="-0.06 0 0.138 -0.365 0 0.138" mass="8.4"/>
          <geom size="0.05" fromto="-0.425 0 -0.03 -0.425 0 0.19"/>
          <body name="forearm_link" pos="-0.425 0 0">
            <joint name="elbow" range="-3.1416 3.1416"/>
            <geom class="ur5e_grey" size="0.038" fromto="-0.05 0 0.007 -0.3922 0 0.007" mass="2.3"/>
            <body name="wrist_1_link" pos="-0.3922 0 0">
              <joint name="wrist_1" class="ur5e_wrist"/>
              <geom size="0.045" fromto="0 0 -0.03 0 0 0.178" mass="1.2"/>
              <body name="wrist_2_link" pos="0 0 0.1333" quat="0.70710678 0.70710678 0 0">
                <joint name="wrist_2" class="ur5e_wrist"/>
                <geom size="0.045" fromto="0 0 0.045 0 0 0.145" mass="1.2"/>
                <body name="wrist_3_link" pos="0 0 0.0997" quat="0.70710678 -0.70710678 0 0">
                  <joint name="wrist_3" class="ur5e_wrist"/>
                  <geom class="ur5e_grey" type="cylinder" size="0.04 0.0223" pos="0 0 0.0673" mass="0.2"/>
                  <geom class="ur5e_dark" size="0.032 0.005" pos="0 0 0.0946" mass="0.05"/>
                  <site name="flange" pos="0 0 0.0996" size="0.005" group="5"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" class="ur5e"/>
    <position name="shoulder_lift" joint="shoulder_lift" class="ur5e"/>
    <position name="elbow" joint="elbow" class="ur5e"/>
    <position name="wrist_1" joint="wrist_1" class="ur5e_wrist"/>
    <position name="wrist_2" joint="wrist_2" class="ur5e_wrist"/>
    <position name="wrist_3" joint="wrist_3" class="ur5e_wrist"/>
  </actuator>
</mujoco>
