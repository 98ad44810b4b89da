<mujoco model="stack">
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
    <body name="block_a" pos="0.1 0 0.02">
      <freejoint name="block_a"/>
      <geom name="block_a" type="box" size="0.02 0.02 0.02" mass="0.1" rgba="0.8 0.2 0.2 1"/>
    </body>
    <body name="block_b" pos="-0.1 0 0.02">
      <freejoint name="block_b"/>
      <geom name="block_b" type="box" size="0.02 0.02 0.02" mass="0.1" rgba="0.2 0.4 0.85 1"/>
    </body>
  </worldbody>
  <!-- The fingers touch only the block being moved (block_a); block_b touches the table and block_a. -->
  <contact>
    <pair geom1="left_pad" geom2="block_a" solimp="0.99 0.999 0.001"/>
    <pair geom1="right_pad" geom2="block_a" solimp="0.99 0.999 0.001"/>
    <pair geom1="block_a" geom2="block_b"/>
    <pair geom1="block_a" geom2="table"/>
    <pair geom1="block_b" geom2="table"/>
  </contact>
  <actuator>
    <position name="left_finger" joint="left_finger" kp="300" ctrlrange="0 0.045"/>
    <position name="right_finger" joint="right_finger" kp="300" ctrlrange="0 0.045"/>
  </actuator>
</mujoco>
