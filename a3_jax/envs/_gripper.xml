<!-- The free-floating parallel gripper shared by every task, included inside <worldbody>.

The hand's four joints (x, y, z slides, yaw hinge) are prescribed by the environment: every physics
substep it writes their position and velocity (a kinematic hand with true velocity, so contacts and
friction see the motion); the large armature makes the constraint solver treat the hand as nearly
immovable within a substep. The two fingers are dynamic slides driven by position actuators.
The hand origin is the grasp point, midway between the finger pads; the pads' inner faces sit at
y = +q and y = -q in the hand frame, so the opening between them is q_left + q_right. -->
<mujoco>
  <body name="hand" pos="0 0 0" gravcomp="1">
    <joint name="hand_x" type="slide" axis="1 0 0" armature="1000"/>
    <joint name="hand_y" type="slide" axis="0 1 0" armature="1000"/>
    <joint name="hand_z" type="slide" axis="0 0 1" armature="1000"/>
    <joint name="hand_yaw" type="hinge" axis="0 0 1" armature="100"/>
    <geom name="palm" type="box" size="0.016 0.06 0.008" pos="0 0 0.045" mass="0.3" rgba="0.25 0.27 0.3 1"/>
    <geom name="wrist" type="cylinder" size="0.012 0.03" pos="0 0 0.083" mass="0" rgba="0.25 0.27 0.3 1"/>
    <body name="left_finger" gravcomp="1">
      <joint name="left_finger" type="slide" axis="0 1 0" damping="8"/>
      <geom name="left_pad" type="box" size="0.012 0.005 0.015" pos="0 0.005 0" mass="0.1" rgba="0.85 0.55 0.2 1"/>
      <geom name="left_link" type="box" size="0.006 0.003 0.0145" pos="0 0.007 0.0225" mass="0" rgba="0.5 0.5 0.55 1"/>
    </body>
    <body name="right_finger" gravcomp="1">
      <joint name="right_finger" type="slide" axis="0 -1 0" damping="8"/>
      <geom name="right_pad" type="box" size="0.012 0.005 0.015" pos="0 -0.005 0" mass="0.1" rgba="0.85 0.55 0.2 1"/>
      <geom name="right_link" type="box" size="0.006 0.003 0.0145" pos="0 -0.007 0.0225" mass="0" rgba="0.5 0.5 0.55 1"/>
    </body>
  </body>
</mujoco>
