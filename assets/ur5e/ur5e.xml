<!--
  UR5e arm, written for cfpc-bench from assets/ur5e/README.md (kinematics and inertias of the
  MuJoCo Menagerie UR5e, BSD-3-Clause, Copyright 2018 ROS Industrial Consortium; no meshes copied).
  Frames follow UR's DH convention: world = robot base frame, joint zeros as on the real arm.
  Visual geoms only (group 2, no collision): the arm never touches the workpiece, only the tool does.
  Actuators are joint position servos (PD) standing in for UR's servoJ joint controller.
-->
<mujoco model="ur5e">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast" timestep="0.001"/>

  <default>
    <default class="ur5e">
      <joint axis="0 1 0" range="-6.28319 6.28319" armature="0.1"/>
      <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.7 0.7 0.72 1"/>
      <general gaintype="fixed" biastype="affine" ctrlrange="-6.2831 6.2831"/>
      <default class="link_dark">
        <geom rgba="0.12 0.12 0.14 1"/>
      </default>
      <default class="link_cap">
        <geom rgba="0.25 0.55 0.80 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Identity wrapper: pin 4.1 drops the pose of the top-level body (pinocchio issue 2782). -->
    <body name="ur5e_root" childclass="ur5e">
      <body name="base" quat="0 0 0 -1">
        <inertial pos="0 0 0" mass="4.0" diaginertia="0.00443333 0.00443333 0.0072"/>
        <geom type="cylinder" size="0.075 0.04" pos="0 0 0.04" class="link_dark"/>
        <body name="shoulder_link" pos="0 0 0.163" gravcomp="1">
          <inertial pos="0 0 0" mass="3.7" diaginertia="0.0102675 0.0102675 0.00666"/>
          <joint name="shoulder_pan_joint" axis="0 0 1"/>
          <geom type="cylinder" size="0.06 0.07" pos="0 0 -0.02" class="link_cap"/>
          <geom type="cylinder" size="0.06 0.065" pos="0 0.065 0" quat="1 1 0 0"/>
          <body name="upper_arm_link" pos="0 0.138 0" quat="1 0 1 0" gravcomp="1">
            <inertial pos="0 0 0.2125" mass="8.393" diaginertia="0.133886 0.133886 0.0151074"/>
            <joint name="shoulder_lift_joint"/>
            <geom type="cylinder" size="0.06 0.06" quat="1 1 0 0" class="link_cap"/>
            <geom type="capsule" size="0.05" fromto="0 0 0.06 0 0 0.365"/>
            <geom type="cylinder" size="0.055 0.06" pos="0 0 0.425" quat="1 1 0 0"/>
            <body name="forearm_link" pos="0 -0.131 0.425" gravcomp="1">
              <inertial pos="0 0 0.196" mass="2.275" diaginertia="0.0311796 0.0311796 0.004095"/>
              <joint name="elbow_joint" range="-3.1415 3.1415"/>
              <geom type="cylinder" size="0.05 0.06" quat="1 1 0 0" class="link_cap"/>
              <geom type="capsule" size="0.038" fromto="0 0 0.05 0 0 0.35"/>
              <body name="wrist_1_link" pos="0 0 0.392" quat="1 0 1 0" gravcomp="1">
                <inertial pos="0 0.127 0" mass="1.219" diaginertia="0.0025599 0.0025599 0.0021942"/>
                <joint name="wrist_1_joint"/>
                <geom type="cylinder" size="0.04 0.05" pos="0 0.06 0" quat="1 1 0 0" class="link_cap"/>
                <body name="wrist_2_link" pos="0 0.127 0" gravcomp="1">
                  <inertial pos="0 0 0.1" mass="1.219" diaginertia="0.0025599 0.0025599 0.0021942"/>
                  <joint name="wrist_2_joint" axis="0 0 1"/>
                  <geom type="cylinder" size="0.04 0.05" pos="0 0 0.05" class="link_cap"/>
                  <body name="wrist_3_link" pos="0 0 0.1" gravcomp="1">
                    <inertial pos="0 0.0771683 0" quat="1 0 0 1" mass="0.1889"
                              diaginertia="0.000132134 9.90863e-05 9.90863e-05"/>
                    <joint name="wrist_3_joint"/>
                    <geom type="cylinder" size="0.04 0.04" pos="0 0.06 0" quat="1 1 0 0" class="link_dark"/>
                    <!-- Tool flange: z = outward flange normal (UR tool frame). Tools attach here. -->
                    <site name="attachment_site" pos="0 0.1 0" quat="-1 1 0 0" size="0.005" group="5"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Joint position servos: tau = kp (q_target - q) - kv qd, limited to UR's joint torques.
         Gains set a ~20 Hz, zeta ~0.75 servo at the home pose (README.md, "Actuators"). -->
    <general class="ur5e" name="shoulder_pan" joint="shoulder_pan_joint"
             gainprm="15000" biasprm="0 -15000 -180" forcerange="-150 150"/>
    <general class="ur5e" name="shoulder_lift" joint="shoulder_lift_joint"
             gainprm="30000" biasprm="0 -30000 -380" forcerange="-150 150"/>
    <general class="ur5e" name="elbow" joint="elbow_joint" ctrlrange="-3.1415 3.1415"
             gainprm="12000" biasprm="0 -12000 -140" forcerange="-150 150"/>
    <general class="ur5e" name="wrist_1" joint="wrist_1_joint"
             gainprm="2000" biasprm="0 -2000 -25" forcerange="-28 28"/>
    <general class="ur5e" name="wrist_2" joint="wrist_2_joint"
             gainprm="2000" biasprm="0 -2000 -25" forcerange="-28 28"/>
    <general class="ur5e" name="wrist_3" joint="wrist_3_joint"
             gainprm="2000" biasprm="0 -2000 -25" forcerange="-28 28"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="-1.5708 -1.5708 1.5708 -1.5708 -1.5708 0"
         ctrl="-1.5708 -1.5708 1.5708 -1.5708 -1.5708 0"/>
  </keyframe>
</mujoco>
