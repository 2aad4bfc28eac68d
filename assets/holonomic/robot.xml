<!--
  Holonomic (omnidirectional) robot for ftcbf-mj: a planar single integrator.
  Defaults = ftcbf_mj.robots.default_params("holonomic").

  Joints: slide x, slide y (world axes: the body is never pre-rotated, the engine writes the
  start yaw into the hinge), hinge yaw. There is no floor contact: the planar joints carry
  the weight, as an ideal omni base would. Velocity actuators track a world-frame velocity
  command; yaw is held by a velocity target of 0.

  Parameters the engine overrides per robot (ftcbf_mj.robots.RobotParams):
    radius    -> chassis cylinder radius    (0.2 m)
    mass      -> chassis geom mass          (3.0 kg)
    max_force -> slide actuator forcerange  (3000 N: a 10 m/s step is tracked in ~20 ms)
    kv        -> slide actuator gain        (900 N s/m: time constant mass/kv = 3.3 ms)

  The chassis cylinder spans 0.03..0.13 m above the floor, the same band as the
  differential-drive chassis, so the two kinds collide with each other.
-->
<mujoco model="holonomic">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="chassis" pos="0 0 0.08">
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_y" type="slide" axis="0 1 0"/>
      <joint name="hinge_yaw" type="hinge" axis="0 0 1"/>
      <geom name="chassis" type="cylinder" size="0.2 0.05" mass="3.0"
            contype="2" conaffinity="2" rgba="0.85 0.45 0.2 1" group="2"/>
      <geom name="heading" type="box" size="0.06 0.015 0.004" pos="0.12 0 0.054"
            contype="0" conaffinity="0" density="0" rgba="1 1 1 1" group="1"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="x" joint="slide_x" kv="900" forcerange="-3000 3000"/>
    <velocity name="y" joint="slide_y" kv="900" forcerange="-3000 3000"/>
    <velocity name="yaw" joint="hinge_yaw" kv="2" forcerange="-50 50"/>
  </actuator>
</mujoco>
