<!-- Drawer Search: the Stretch in front of one cabinet of N drawers stacked vertically; one of
     them holds the object. The cabinet and drawers are generated from the option count
     (cpp/sim/drawer_search.cc) into the OPTIONS marker. Collision bits: world 1, drawers 8
     (touch only the robot), so drawers and cabinet are never tested against each other. -->
<mujoco model="drawer_search">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="Euler"/>
  <size njmax="500" nconmax="100"/>
  <visual>
    <quality offsamples="0" shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
  </visual>
  <include file="stretch.xml"/>
  <worldbody>
    <light name="top" pos="0 0.3 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.8 0.8 0.75 1" contype="1" conaffinity="4"/>
    <camera name="view" pos="1.4 -1.2 1.6" xyaxes="0.757 0.654 0 -0.272 0.315 0.909"/>
    <!-- @OPTIONS@ -->
  </worldbody>
</mujoco>
