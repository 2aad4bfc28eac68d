<!--
  ftcbf-mj arena: the world every fleet is attached into.

  The engine (ftcbf_mj/engines/mujoco_engine.py) loads this file with MjSpec, overrides
  option/timestep and the floor size, then attaches one copy of a robot model per agent
  with the name prefix "agent_<i>/".

  Collision bits (see assets/README.md):
    floor   contype 1 conaffinity 0   (touches nothing through the bits; the engine adds one explicit
                                       contact pair per wheel: wheels touch the floor only)
    wheels  contype 0 conaffinity 1   (in robot.xml; the engine clears them for the explicit pairs)
    chassis contype 2 conaffinity 2   (robot-robot contact only)
    obstacles contype 2 conaffinity 2 (static world geoms "obstacle_<k>", added by the engine:
                                       they touch chassis only)
-->
<mujoco model="ftcbf_arena">
  <compiler angle="radian" autolimits="true"/>
  <!-- solver CG, tolerance 1e-6, islands off: the cheapest solve of a fleet's many small, separate
       contact problems (wheels on the floor), measured in assets/README.md "Physics cost" -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"
          solver="CG" tolerance="1e-6">
    <flag island="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <quality shadowsize="2048"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.1 0.15 0.25"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" rgb2="0.72 0.72 0.7"
             width="300" height="300" mark="edge" markrgb="0.6 0.6 0.6"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.05"/>
    <!-- static obstacles (walls, shelves, pillars) the engine adds from the scene's [[obstacles]] -->
    <material name="obstacle" rgba="0.55 0.52 0.48 1" specular="0.2" reflectance="0.02"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 30" dir="0 0 -1" directional="true" diffuse="0.6 0.6 0.6"
           castshadow="false"/>
    <!-- size: half extents in x and y (m); the engine sets them from arena_half_extent. -->
    <geom name="floor" type="plane" size="20 20 0.05" material="grid"
          contype="1" conaffinity="0" friction="1 0.005 0.0001"/>
  </worldbody>
</mujoco>
