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
        <!-- sensor tool side 0.15 kg + spindle 1.0 kg + disc 0.2 kg; combined, about the sensor frame -->
        <inertial pos="0 0 0.0715" mass="1.35" diaginertia="0.00244 0.00244 0.00108"/>
        <geom class="visual" type="cylinder" size="0.04 0.01" pos="0 0 0.01" rgba="0.85 0.6 0.1 1"/>
        <geom class="visual" type="cylinder" size="0.035 0.05" pos="0 0 0.07" rgba="0.2 0.2 0.22 1"/>
        <geom class="visual" type="cylinder" size="0.05 0.004" pos="0 0 0.124" rgba="0.55 0.35 0.3 1"/>
        <geom name="disc_face" type="sphere" size="0.05" pos="0 0 0.078" density="0"
              contype="1" conaffinity="0" condim="1" friction="0 0.005 0.0001"
              solref="0.002 1" solimp="0.99 0.999 0.0005" group="3" rgba="0.55 0.35 0.3 0.3"/>
        <site name="tcp" pos="0 0 0.128" size="0.005" group="5"/>
      </body>
    </body>
  </worldbody>
  <sensor>
    <force name="ft_force" site="ft_sensor"/>
    <torque name="ft_torque" site="ft_sensor"/>
  </sensor>
</mujoco>
