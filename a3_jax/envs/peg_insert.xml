<mujoco model="peg_insert">
  <compiler angle="radian" autolimits="true"/>
  <!-- Options are the defaults the env applies (timestep, iterations, ls_iterations are overridable
       through a3_jax.envs.make); joint limits are off (nothing relies on them) and damping is explicit. -->
  <option timestep="0.01" iterations="2" ls_iterations="4" solver="Newton" cone="pyramidal">
    <flag eulerdamp="disable" limit="disable"/>
  </option>
  <size memory="1M"/>
  <visual><global offwidth="640" offheight="480"/><quality shadowsize="2048"/></visual>
  <!-- Nothing collides through contype/conaffinity; every contact is an explicit <pair> below. -->
  <default><geom contype="0" conaffinity="0" condim="3" friction="1 0.005 0.0001"/></default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.92 0.93 0.96" rgb2="0.62 0.66 0.72" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" rgb2="0.74 0.74 0.72" width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="6 6"/>
  </asset>
  <worldbody>
    <light pos="0 -0.3 1.2" dir="0 0.2 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="table" type="plane" size="0.4 0.4 0.01" material="table"/>
    <include file="_gripper.xml"/>
    <body name="peg" pos="0.1 0 0.04">
      <freejoint name="peg"/>
      <geom name="peg" type="box" size="0.012 0.012 0.04" mass="0.1" rgba="0.85 0.75 0.2 1"/>
    </body>
    <!-- The fixture: a square hole of 13 mm half width (1 mm clearance each side of the 24 mm peg)
         and 30 mm depth, walled by four capsules whose rounded tops act as a small chamfer. It is a
         mocap body so the env can place it per episode. -->
    <body name="fixture" mocap="true" pos="-0.1 0 0">
      <geom name="wall_xp" type="capsule" size="0.015 0.028" pos="0.028 0 0.015" zaxis="0 1 0" rgba="0.35 0.35 0.4 1"/>
      <geom name="wall_xn" type="capsule" size="0.015 0.028" pos="-0.028 0 0.015" zaxis="0 1 0" rgba="0.35 0.35 0.4 1"/>
      <geom name="wall_yp" type="capsule" size="0.015 0.028" pos="0 0.028 0.015" zaxis="1 0 0" rgba="0.35 0.35 0.4 1"/>
      <geom name="wall_yn" type="capsule" size="0.015 0.028" pos="0 -0.028 0.015" zaxis="1 0 0" rgba="0.35 0.35 0.4 1"/>
    </body>
  </worldbody>
  <!-- The fingers touch only the peg; the peg touches the table and the four walls. -->
  <contact>
    <pair geom1="left_pad" geom2="peg" solimp="0.99 0.999 0.001"/>
    <pair geom1="right_pad" geom2="peg" solimp="0.99 0.999 0.001"/>
    <pair geom1="peg" geom2="table"/>
    <pair geom1="peg" geom2="wall_xp"/>
    <pair geom1="peg" geom2="wall_xn"/>
    <pair geom1="peg" geom2="wall_yp"/>
    <pair geom1="peg" geom2="wall_yn"/>
  </contact>
  <actuator>
    <position name="left_finger" joint="left_finger" kp="300" ctrlrange="0 0.045"/>
    <position name="right_finger" joint="right_finger" kp="300" ctrlrange="0 0.045"/>
  </actuator>
</mujoco>
