<!--
  Differential-drive robot (unicycle) for ftcbf-mj. Defaults = ftcbf_mj.robots.default_params("diffdrive").

  Frame: the chassis body origin is the wheel-axle centre, at height wheel_radius above the
  floor; +x is forward, the wheels spin about +y (positive speed drives the robot forward).
  The controller steers the point lookahead = 0.1 m ahead of this origin (not a model element).

  Joints: slide x, slide y (world axes: the engine never pre-rotates the body, it writes the
  start yaw into hinge_yaw, as for the holonomic robot), slide z and hinge yaw, then one hinge
  per wheel. The chassis stays level (no roll or pitch degree of freedom): the slide z lets the
  two wheels carry the whole weight on their floor contacts, which is what the two frictionless
  casters of a real robot of this kind leave them (see assets/README.md, "Physics cost").

  Parameters the engine overrides per robot (ftcbf_mj.robots.RobotParams):
    radius           -> chassis geom radius            (0.2 m)
    mass             -> chassis body inertial mass     (4.0 kg; inertia of a solid cylinder)
    wheel_radius     -> wheel sphere radius, body height                    (0.08 m)
    track_width      -> wheel bodies at y = +-track_width/2                 (0.30 m)
    max_wheel_speed  -> actuator ctrlrange             (25 rad/s: 2.0 m/s top speed)
    max_wheel_torque -> actuator forcerange            (0.6 N m per wheel)
    kv               -> velocity actuator gain         (5 N m s/rad)

  Contacts: wheels are spheres (one floor contact each, priority 1 so their friction
  and solref win when this file is loaded on a floor of contype 1); the engine turns them
  into explicit wheel-floor pairs with these same values and clears their collision bits;
  the chassis cylinder touches only other robots' chassis (contype/conaffinity 2/2).
  Visual-only geoms are in group 1 with density 0 and no collisions; collision spheres of
  the wheels are group 3.
-->
<mujoco model="diffdrive">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="chassis" pos="0 0 0.08">
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_y" type="slide" axis="0 1 0"/>
      <joint name="slide_z" type="slide" axis="0 0 1"/>
      <joint name="hinge_yaw" type="hinge" axis="0 0 1"/>
      <!-- centre of mass 5 mm behind the axle: spinning in place needs almost no centripetal force -->
      <inertial pos="-0.005 0 0" mass="4.0" diaginertia="0.04333 0.04333 0.08"/>
      <geom name="chassis" type="cylinder" size="0.2 0.05" pos="0 0 0"
            contype="2" conaffinity="2" density="0" rgba="0.2 0.45 0.85 1" group="2"/>
      <geom name="heading" type="box" size="0.06 0.015 0.004" pos="0.12 0 0.054"
            contype="0" conaffinity="0" density="0" rgba="1 1 1 1" group="1"/>
      <body name="left_wheel" pos="0 0.15 0">
        <joint name="left_hinge" type="hinge" axis="0 1 0" armature="0.002"/>
        <geom name="left_wheel" type="sphere" size="0.08" mass="0.2"
              contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001"
              solref="0.02 1" rgba="0.1 0.1 0.1 1" group="3"/>
        <geom name="left_tyre" type="cylinder" size="0.08 0.015" zaxis="0 1 0"
              contype="0" conaffinity="0" density="0" rgba="0.1 0.1 0.1 1" group="1"/>
      </body>
      <body name="right_wheel" pos="0 -0.15 0">
        <joint name="right_hinge" type="hinge" axis="0 1 0" armature="0.002"/>
        <geom name="right_wheel" type="sphere" size="0.08" mass="0.2"
              contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001"
              solref="0.02 1" rgba="0.1 0.1 0.1 1" group="3"/>
        <geom name="right_tyre" type="cylinder" size="0.08 0.015" zaxis="0 1 0"
              contype="0" conaffinity="0" density="0" rgba="0.1 0.1 0.1 1" group="1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="left" joint="left_hinge" kv="5" ctrlrange="-25 25" forcerange="-0.6 0.6"/>
    <velocity name="right" joint="right_hinge" kv="5" ctrlrange="-25 25" forcerange="-0.6 0.6"/>
  </actuator>
</mujoco>
