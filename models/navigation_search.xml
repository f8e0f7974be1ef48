<!-- Navigation Search: a walled 10 x 10 m world with N rooms (floor patches of 1 m radius,
     generated into the OPTIONS marker, cpp/sim/navigation_search.cc). The robot starts at
     (-4, 0) facing 180 degrees. Collision bits: walls 1 (touch the robot), floor touches nothing
     of the robot, so every contact is a collision with a wall. -->
<mujoco model="navigation_search">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="Euler"/>
  <size njmax="200" nconmax="40"/>
  <visual>
    <quality offsamples="0" shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
    <map zfar="60"/>
  </visual>
  <include file="stretch.xml"/>
  <worldbody>
    <light name="top" pos="0 0 8" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="5 5 0.1" rgba="0.8 0.8 0.75 1" contype="1" conaffinity="4"/>
    <camera name="view" pos="0 -7.5 11" xyaxes="1 0 0 0 0.83 0.56"/>
    <body name="walls">
      <geom name="wall_n" type="box" size="5.1 0.05 0.4" pos="0 5.05 0.4" contype="1" conaffinity="6" rgba="0.6 0.6 0.65 1"/>
      <geom name="wall_s" type="box" size="5.1 0.05 0.4" pos="0 -5.05 0.4" contype="1" conaffinity="6" rgba="0.6 0.6 0.65 1"/>
      <geom name="wall_e" type="box" size="0.05 5.0 0.4" pos="5.05 0 0.4" contype="1" conaffinity="6" rgba="0.6 0.6 0.65 1"/>
      <geom name="wall_w" type="box" size="0.05 5.0 0.4" pos="-5.05 0 0.4" contype="1" conaffinity="6" rgba="0.6 0.6 0.65 1"/>
    </body>
    <!-- @OPTIONS@ -->
  </worldbody>
</mujoco>
