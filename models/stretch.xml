<!-- A Hello Robot Stretch authored from public facts (../shared/TASKS.md), primitive geoms only.
     Base frame: x forward, y left, z up; the telescoping arm extends along +y (the real robot's
     arm points to its right; this model is its mirror image, which changes nothing here).
     Base: planar joints (x, y, yaw) driven as velocities: heavy joint damping D (implicit under
     Euler) plus a motor of gear D, so ctrl is the commanded velocity. Tasks set D per scene.
     Lift, arm, wrist yaw and fingers: position servos (general actuators, stiffness in the
     actuator, damping in the joint). The lift servo's constant bias cancels gravity (set in code
     from the subtree mass). Collision bits: robot contype 2, conaffinity 12 (objects 4, drawers 8). -->
<mujoco model="stretch">
  <default>
    <default class="robot">
      <geom contype="2" conaffinity="12" rgba="0.15 0.15 0.15 1" friction="0.5 0.005 0.0001"/>
      <default class="robot_visual">
        <geom contype="0" conaffinity="0" group="1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0" childclass="robot">
      <joint name="base_x" type="slide" axis="1 0 0" damping="1000"/>
      <joint name="base_y" type="slide" axis="0 1 0" damping="1000"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" damping="200"/>
      <inertial pos="0 0 0.1" mass="20" diaginertia="0.35 0.35 0.4"/>
      <geom name="base_shell" type="box" size="0.17 0.17 0.08" pos="0 0 0.1"/>
      <geom name="wheel_l" class="robot_visual" type="cylinder" size="0.0508 0.02" pos="0.05 0.1577 0.0508" euler="1.5708 0 0"/>
      <geom name="wheel_r" class="robot_visual" type="cylinder" size="0.0508 0.02" pos="0.05 -0.1577 0.0508" euler="1.5708 0 0"/>
      <geom name="caster" class="robot_visual" type="sphere" size="0.025" pos="-0.13 0 0.025"/>
      <geom name="mast" type="box" size="0.03 0.03 0.6" pos="0 0 0.78" mass="1.8"/>
      <geom name="head" class="robot_visual" type="box" size="0.05 0.08 0.05" pos="0 0 1.42"/>
      <site name="base_site" pos="0 0 0.1"/>

      <!-- Lift carriage: z = 0.1 + lift. -->
      <body name="lift_carriage" pos="0 0 0.1">
        <joint name="lift" type="slide" axis="0 0 1" range="0 1.1" damping="250" armature="1"/>
        <geom name="carriage" type="box" size="0.05 0.05 0.04" mass="3.0" rgba="0.3 0.3 0.3 1"/>
        <geom name="arm_outer" type="box" size="0.02 0.15 0.02" pos="0 0.2 0" mass="0.3"/>

        <!-- Telescoping arm: one slide joint for the total extension of the four segments. -->
        <body name="arm" pos="0 0 0">
          <joint name="arm" type="slide" axis="0 1 0" range="0 0.52" damping="90" armature="1"/>
          <geom name="arm_inner" type="box" size="0.015 0.15 0.015" pos="0 0.2 0" mass="0.3"/>

          <body name="wrist" pos="0 0.35 0">
            <joint name="wrist_yaw" type="hinge" axis="0 0 1" range="-1.75 4" damping="1" armature="0.05"/>
            <geom name="wrist_housing" type="cylinder" size="0.02 0.025" mass="0.1" rgba="0.3 0.3 0.3 1"/>
            <!-- Gripper: palm face at y = 0.05; a 0.045 m deep pocket between it and the finger
                 tips; `grip` marks the pocket centre. Fingers slide across (x), 0 = closed. -->
            <body name="gripper" pos="0 0 0">
              <geom name="palm" type="box" size="0.06 0.01 0.03" pos="0 0.04 0" mass="0.2"/>
              <site name="grip" pos="0 0.0725 0" size="0.005"/>
              <body name="finger_l" pos="0.012 0 0">
                <joint name="finger_l" type="slide" axis="1 0 0" range="0 0.04" damping="6" armature="0.05"/>
                <geom name="finger_l" type="box" size="0.004 0.0275 0.015" pos="0.004 0.0775 0" mass="0.05"/>
                <geom name="tip_l" type="box" size="0.006 0.005 0.015" pos="-0.006 0.1 0" mass="0.01"/>
              </body>
              <body name="finger_r" pos="-0.012 0 0">
                <joint name="finger_r" type="slide" axis="-1 0 0" range="0 0.04" damping="6" armature="0.05"/>
                <geom name="finger_r" type="box" size="0.004 0.0275 0.015" pos="-0.004 0.0775 0" mass="0.05"/>
                <geom name="tip_r" type="box" size="0.006 0.005 0.015" pos="0.006 0.1 0" mass="0.01"/>
              </body>
              <!-- @END_EFFECTOR@ -->
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="base_x" joint="base_x" gear="1000" ctrlrange="-0.3 0.3" ctrllimited="true"/>
    <motor name="base_y" joint="base_y" gear="1000" ctrlrange="-0.3 0.3" ctrllimited="true"/>
    <motor name="base_yaw" joint="base_yaw" gear="200" ctrlrange="-1 1" ctrllimited="true"/>
    <general name="lift" joint="lift" ctrlrange="0 1.1" ctrllimited="true" gainprm="3000" biastype="affine" biasprm="0 -3000 0"/>
    <general name="arm" joint="arm" ctrlrange="0 0.52" ctrllimited="true" gainprm="1000" biastype="affine" biasprm="0 -1000 0"/>
    <general name="wrist_yaw" joint="wrist_yaw" ctrlrange="-1.75 4" ctrllimited="true" gainprm="5" biastype="affine" biasprm="0 -5 0"/>
    <general name="finger_l" joint="finger_l" ctrlrange="0 0.04" ctrllimited="true" gainprm="100" biastype="affine" biasprm="0 -100 0"/>
    <general name="finger_r" joint="finger_r" ctrlrange="0 0.04" ctrllimited="true" gainprm="100" biastype="affine" biasprm="0 -100 0"/>
  </actuator>
</mujoco>
