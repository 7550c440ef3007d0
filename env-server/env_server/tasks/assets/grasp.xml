<!-- RobotGrasp-v0 / RobotGraspDiscrete-v0 (env_server/tasks/grasp.py): a tabletop,
     a parallel-jaw gripper on three slide joints, one block, one fixed camera.
     The hand's joint positions are the grip point's world position (the hand body
     sits 0.06 above the grip point), so the x/y/z position targets are grip-point
     coordinates; their ctrlrange is the workspace. -->
<mujoco model="robot_grasp">
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <global offwidth="84" offheight="84"/>
    <quality shadowsize="0"/>
  </visual>
  <default>
    <!-- Stiff contacts (time constant 2 timesteps): softer ones let a held block creep down the fingers. -->
    <geom friction="1 0.005 0.0001" solref="0.004 1"/>
  </default>

  <worldbody>
    <light pos="0 -0.3 1.2" dir="0 0.25 -1" diffuse="0.8 0.8 0.8" castshadow="false"/>
    <camera name="front" pos="0 -0.36 0.78" xyaxes="1 0 0 0 0.879 0.477" fovy="48"/>
    <geom name="table" type="box" size="0.35 0.35 0.02" pos="0 0 -0.02" rgba="0.6 0.55 0.45 1"/>

    <body name="hand" pos="0 0 0.06" gravcomp="1">
      <joint name="hand_x" type="slide" axis="1 0 0"/>
      <joint name="hand_y" type="slide" axis="0 1 0"/>
      <joint name="hand_z" type="slide" axis="0 0 1"/>
      <geom name="palm" type="box" size="0.06 0.015 0.01" mass="0.3" rgba="0.2 0.2 0.25 1"/>
      <site name="grip" pos="0 0 -0.06" size="0.004" rgba="0 0 0 0"/>
      <!-- Each finger's joint position is the distance of its inner face from the centre. -->
      <body name="left_finger" gravcomp="1">
        <joint name="left_finger" type="slide" axis="-1 0 0" range="0 0.045" damping="14"/>
        <geom name="left_finger" type="box" size="0.006 0.012 0.035" pos="-0.006 0 -0.045" mass="0.05"
              rgba="0.2 0.4 0.9 1"/>
      </body>
      <body name="right_finger" gravcomp="1">
        <joint name="right_finger" type="slide" axis="1 0 0" range="0 0.045" damping="14"/>
        <geom name="right_finger" type="box" size="0.006 0.012 0.035" pos="0.006 0 -0.045" mass="0.05"
              rgba="0.2 0.4 0.9 1"/>
      </body>
    </body>

    <body name="block" pos="0 0 0.025">
      <freejoint name="block"/>
      <geom name="block" type="box" size="0.025 0.025 0.025" mass="0.1" rgba="0.9 0.2 0.15 1"/>
    </body>
  </worldbody>

  <contact>
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <actuator>
    <position name="x" joint="hand_x" kp="10000" kv="130" ctrlrange="-0.15 0.15" forcerange="-30 30"/>
    <position name="y" joint="hand_y" kp="10000" kv="130" ctrlrange="-0.15 0.15" forcerange="-30 30"/>
    <position name="z" joint="hand_z" kp="10000" kv="130" ctrlrange="0.022 0.2" forcerange="-30 30"/>
    <position name="left_finger" joint="left_finger" kp="1000" ctrlrange="0 0.045" forcerange="-10 10"/>
    <position name="right_finger" joint="right_finger" kp="1000" ctrlrange="0 0.045" forcerange="-10 10"/>
  </actuator>
</mujoco>
