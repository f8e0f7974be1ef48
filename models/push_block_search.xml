<!-- Push Block Search: a 4 cm block (density 5000) on a table in front of the Stretch's arm; N goal
     spots on an arc around it (generated into the OPTIONS marker, cpp/sim/push_block_search.cc).
     The end effector is a rod under the gripper (END_EFFECTOR marker). Collision bits: world 1,
     robot 2, block 4; the robot never touches the floor. -->
<mujoco model="push_block_search">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="Euler"/>
  <size njmax="300" nconmax="60"/>
  <visual>
    <quality offsamples="0" shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
  </visual>
  <include file="stretch.xml"/>
  <worldbody>
    <light name="top" pos="0 0.5 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.8 0.8 0.75 1" contype="1" conaffinity="4"/>
    <camera name="view" pos="0.5 1.35 1.15" xyaxes="-0.825 0.565 0 -0.379 -0.553 0.742"/>
    <body name="table" pos="0 0.85 0.15">
      <geom name="table" type="box" size="0.45 0.3 0.15" contype="1" conaffinity="6" friction="0.3 0.005 0.0001" rgba="0.6 0.5 0.4 1"/>
    </body>
    <body name="block" pos="0 0.7 0.32">
      <joint name="block" type="free"/>
      <geom name="block" type="box" size="0.02 0.02 0.02" density="5000" contype="4" conaffinity="7" friction="0.3 0.005 0.0001" rgba="0.9 0.8 0.1 1"/>
    </body>
    <!-- @OPTIONS@ -->
  </worldbody>
</mujoco>
