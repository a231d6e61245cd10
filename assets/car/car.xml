<mujoco model="f1tenth">
  <!--
    An F1TENTH car (Traxxas Slash 4x4 chassis): the common F1TENTH parameters of f1tenth_mj.vehicle.VehicleParams.
    The chassis frame sits at the centre of gravity (x forward, z up). Each front wheel turns on its own
    steering hinge (Ackermann angles come from one bicycle-model angle, see f1tenth_mj/sim/car_model.py).
    Four-wheel drive like the real car: each axle's two wheels share one torque through a tendon (an open
    differential), and the axles are servoed to their rolling speeds (the front turns 1/cos(steering) faster).
    Tyres are spheres that touch only the floor, through explicit contact
    pairs (scene.xml, or car_model.attach_car), so they never collide with their own chassis.
    The numbers here are the VehicleParams defaults; car_model.car_spec rewrites them for other parameters.
  -->
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.005" integrator="implicitfast" cone="elliptic"/>

  <default>
    <default class="f1tenth">
      <default class="steering">
        <joint axis="0 0 1" range="-0.519779 0.519779" armature="0.001"/>
        <position kp="50" dampratio="1" ctrlrange="-0.472526 0.472526"/>
      </default>
      <default class="wheel">
        <joint axis="0 1 0" armature="0.0001"/>
      </default>
      <default class="drive">
        <!-- kv: the car's speed follows the axle servos with a time constant of mass / (2 kv) = 19 ms, nearly
             four physics steps: a stiffer servo coupled to the chassis through the tyre contacts rings at the
             physics step (the car's yaw rate chatters and it slides out of corners it holds at finer steps). -->
        <velocity kv="100" gear="0.05" forcerange="-35.5674 35.5674"/>
      </default>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0" material="carbon"/>
        <default class="tyre_visual">
          <geom type="cylinder" size="0.05 0.0225" quat="0.707107 0.707107 0 0" material="tyre"/>
        </default>
        <default class="spoke_visual">
          <geom type="box" size="0.035 0.0235 0.006" material="rim"/>
        </default>
      </default>
      <default class="collision">
        <geom group="3"/>
        <default class="chassis_collision">
          <!-- The box is the footprint shrunk by its margin: contacts start at the footprint's edge. A nearly
               hard contact (dominating the walls' own parameters through solmix; its time constant below two
               physics steps, which MuJoCo raises to exactly two, the stiffest the step allows) stops the car
               within a few physics steps, so that even at 20 m/s it never reaches the middle of a one-cell-thick
               wall (a car that fast takes shorter physics steps, see mujoco_sim.MAX_STEP_TRAVEL). -->
          <geom type="box" contype="1" conaffinity="0" margin="0.02" size="0.27 0.135 0.03"
            solref="0.002 1" solimp="0.99 0.999 0.001 0.5 2" solmix="1000"/>
        </default>
        <default class="tyre">
          <geom type="sphere" size="0.05" contype="0" conaffinity="0" condim="3" friction="1 0.005 0.0001"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="carbon" rgba="0.12 0.12 0.13 1"/>
    <material name="deck" rgba="0.85 0.2 0.15 1"/>
    <material name="battery" rgba="0.2 0.35 0.8 1"/>
    <material name="lidar" rgba="0.15 0.15 0.15 1"/>
    <material name="bumper" rgba="0.9 0.75 0.1 1"/>
    <material name="tyre" rgba="0.05 0.05 0.05 1"/>
    <material name="rim" rgba="0.75 0.75 0.78 1"/>
  </asset>

  <worldbody>
    <body name="chassis" pos="0 0 0.074" childclass="f1tenth">
      <freejoint name="chassis"/>
      <inertial pos="-0.004116 0 0.003704" mass="3.24" diaginertia="0.005931 0.019363 0.024176"/>
      <camera name="chase" pos="-1.2 0 0.55" xyaxes="0 -1 0 0.42 0 0.9"/>
      <camera name="top" mode="track" pos="0 0 4" xyaxes="1 0 0 0 1 0"/>
      <site name="lidar" pos="0.12 0 0.06" size="0.01" group="2"/>
      <geom name="chassis_collision" class="chassis_collision" pos="0 0 -0.004"/>
      <geom name="chassis_plate" class="visual" type="box" size="0.22 0.08 0.006" pos="0 0 -0.035"/>
      <geom name="top_deck" class="visual" type="box" size="0.16 0.09 0.004" pos="0 0 0.03" material="deck"/>
      <geom name="battery" class="visual" type="box" size="0.08 0.035 0.02" pos="-0.02 0 -0.01" material="battery"/>
      <geom name="lidar" class="visual" type="cylinder" size="0.03 0.02" pos="0.12 0 0.05" material="lidar"/>
      <geom name="front_bumper" class="visual" type="box" size="0.01 0.145 0.015" pos="0.28 0 -0.03" material="bumper"/>
      <geom name="rear_bumper" class="visual" type="box" size="0.01 0.145 0.015" pos="-0.28 0 -0.03" material="bumper"/>

      <body name="front_left_knuckle" pos="0.15875 0.135 -0.024">
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-05 1e-05 1e-05"/>
        <joint name="front_left_steer" class="steering"/>
        <body name="front_left_wheel">
          <inertial pos="0 0 0" mass="0.1" diaginertia="7.94e-05 0.000125 7.94e-05"/>
          <joint name="front_left_wheel" class="wheel"/>
          <geom name="front_left_tyre" class="tyre"/>
          <geom name="front_left_tyre_visual" class="tyre_visual"/>
          <geom name="front_left_spoke" class="spoke_visual"/>
        </body>
      </body>
      <body name="front_right_knuckle" pos="0.15875 -0.135 -0.024">
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-05 1e-05 1e-05"/>
        <joint name="front_right_steer" class="steering"/>
        <body name="front_right_wheel">
          <inertial pos="0 0 0" mass="0.1" diaginertia="7.94e-05 0.000125 7.94e-05"/>
          <joint name="front_right_wheel" class="wheel"/>
          <geom name="front_right_tyre" class="tyre"/>
          <geom name="front_right_tyre_visual" class="tyre_visual"/>
          <geom name="front_right_spoke" class="spoke_visual"/>
        </body>
      </body>
      <body name="rear_left_wheel" pos="-0.17145 0.135 -0.024">
        <inertial pos="0 0 0" mass="0.1" diaginertia="7.94e-05 0.000125 7.94e-05"/>
        <joint name="rear_left_wheel" class="wheel"/>
        <geom name="rear_left_tyre" class="tyre"/>
        <geom name="rear_left_tyre_visual" class="tyre_visual"/>
        <geom name="rear_left_spoke" class="spoke_visual"/>
      </body>
      <body name="rear_right_wheel" pos="-0.17145 -0.135 -0.024">
        <inertial pos="0 0 0" mass="0.1" diaginertia="7.94e-05 0.000125 7.94e-05"/>
        <joint name="rear_right_wheel" class="wheel"/>
        <geom name="rear_right_tyre" class="tyre"/>
        <geom name="rear_right_tyre_visual" class="tyre_visual"/>
        <geom name="rear_right_spoke" class="spoke_visual"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- The mean wheel angle of each axle: a velocity servo on it gives both wheels the same torque, an open
         differential. The two axles are servoed apart (car_model), so neither scrubs in a turn. -->
    <fixed name="front_axle">
      <joint joint="front_left_wheel" coef="0.5"/>
      <joint joint="front_right_wheel" coef="0.5"/>
    </fixed>
    <fixed name="rear_axle">
      <joint joint="rear_left_wheel" coef="0.5"/>
      <joint joint="rear_right_wheel" coef="0.5"/>
    </fixed>
  </tendon>

  <actuator>
    <position name="front_left_steering" class="steering" joint="front_left_steer"/>
    <position name="front_right_steering" class="steering" joint="front_right_steer"/>
    <!-- gear = wheel radius, so the control is the axle's mean wheel surface speed (m/s). The simulator
         (f1tenth_mj/sim/mujoco_sim.py) shares the two servos' stiffness and force limits by axle load. -->
    <velocity name="front_drive" class="drive" tendon="front_axle"/>
    <velocity name="rear_drive" class="drive" tendon="rear_axle"/>
  </actuator>

  <sensor>
    <!-- Contacts of the chassis box: with a wall or an obstacle (or the floor, had the car rolled over). -->
    <contact name="chassis_contacts" geom1="chassis_collision" data="found"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 0.074 1 0 0 0 0 0 0 0 0 0" ctrl="0 0 0 0"/>
  </keyframe>
</mujoco>
