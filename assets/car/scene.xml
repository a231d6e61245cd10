<mujoco model="f1tenth scene">
  <!-- The car alone on a floor, for viewing (python -m mujoco.viewer assets/car/scene.xml) and tests. -->
  <include file="car.xml"/>

  <statistic center="0 0 0.1" extent="1.0"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture name="groundplane" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
      markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" material="groundplane"/>
  </worldbody>

  <contact>
    <!-- The tyres touch only the floor (friction = VehicleParams.friction). -->
    <pair name="front_left_tyre_floor" geom1="floor" geom2="front_left_tyre" condim="3" friction="1 1 0.005 0.0001 0.0001" solref="0.01 1"/>
    <pair name="front_right_tyre_floor" geom1="floor" geom2="front_right_tyre" condim="3" friction="1 1 0.005 0.0001 0.0001" solref="0.01 1"/>
    <pair name="rear_left_tyre_floor" geom1="floor" geom2="rear_left_tyre" condim="3" friction="1 1 0.005 0.0001 0.0001" solref="0.01 1"/>
    <pair name="rear_right_tyre_floor" geom1="floor" geom2="rear_right_tyre" condim="3" friction="1 1 0.005 0.0001 0.0001" solref="0.01 1"/>
  </contact>
</mujoco>
