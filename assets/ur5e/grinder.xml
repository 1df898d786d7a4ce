<!--
  Six-axis F/T sensor (NRS-6050-D80-like) and a grinding spindle with a disc, attached to the UR5e
  flange (assets/ur5e/README.md, "Tool"). Frame: z along the spindle, away from the flange.
  The sensor's measuring plane is the site `ft_sensor`; MuJoCo's force/torque sensors there report
  the wrench that the flange-side half (`ft_mount`) exerts on everything tool-side (`tool`), in the
  `ft_sensor` frame. The disc's working face is a spherical cap of radius 50 mm whose lowest point is
  the site `tcp`: smooth contact on planes, slopes, cylinders and step edges.
-->
<mujoco model="grinder">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" density="0"/>
    </default>
  </default>
  <worldbody>
    <body name="ft_mount">
      <!-- flange-side half of the F/T sensor -->
      <inertial pos="0 0 0.01" mass="0.15" diaginertia="7.0e-5 7.0e-5 1.2e-4"/>
      <geom class="visual" type="cylinder" size="0.04 0.01" pos="0 0 0.01" rgba="0.85 0.6 0.1 1"/>
      <body name="tool" pos="0 0 0.02">
        <site name="ft_sensor" size="0.006" group="5"/>
        <!-- sensor tool side 0.15 kg (z 0-20 mm) + spindle motor 1.0 kg (z 20-120 mm); the disc is its own body -->
        <inertial pos="0 0 0.062174" mass="1.15" diaginertia="0.00190 0.00190 0.00068"/>
        <geom class="visual" type="cylinder" size="0.04 0.01" pos="0 0 0.01" rgba="0.85 0.6 0.1 1"/>
        <geom class="visual" type="cylinder" size="0.035 0.05" pos="0 0 0.07" rgba="0.2 0.2 0.22 1"/>
        <site name="tcp" pos="0 0 0.128" size="0.005" group="5"/>
        <!-- The disc spins about an axis inclined 10 deg to the tool axis (about tool y), as a disc
             grinder is held at a small angle: the contact point then moves at omega R sin(10 deg)
             and friction loads the sensor tangentially. The working face is a spherical cap of
             radius 50 mm centred on the spin axis, so spinning does not move the contact geometry. -->
        <body name="disc" pos="0 0 0.078">
          <joint name="spindle" type="hinge" axis="0.173648 0 0.984808" armature="0.0" damping="0.0001"/>
          <!-- balanced: centre of mass and principal axis on the spin axis, 46 mm out -->
          <inertial pos="0.0079878 0 0.0453012" quat="0.996195 0 0.0871557 0" mass="0.2"
                    diaginertia="1.3e-4 1.3e-4 2.5e-4"/>
          <geom class="visual" type="cylinder" size="0.05 0.004" pos="0.0079878 0 0.0453012"
                quat="0.996195 0 0.0871557 0" rgba="0.55 0.35 0.3 1"/>
          <geom name="disc_face" type="sphere" size="0.05" density="0"
                contype="1" conaffinity="0" condim="1" friction="0 0.005 0.0001"
                solref="0.002 1" solimp="0.99 0.999 0.0005" group="3" rgba="0.55 0.35 0.3 0.3"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- spindle motor: velocity servo, ctrl = target speed (rad/s), 3000 rpm = 314 rad/s -->
    <velocity name="spindle_motor" joint="spindle" kv="0.05" ctrlrange="0 700" forcerange="-2 2"/>
  </actuator>
  <sensor>
    <force name="ft_force" site="ft_sensor"/>
    <torque name="ft_torque" site="ft_sensor"/>
  </sensor>
</mujoco>
