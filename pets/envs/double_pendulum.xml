<!-- Double pendulum of the PILCO reference scenario (Deisenroth et al., 2015): two uniform
     links of 0.5 m and 0.5 kg each (thin capsules: inertia m l^2 / 12 about the centre), no
     joint friction, a motor on each joint with torque within +-2 Nm.
     qpos = [theta1, theta2] (rad): theta1 the inner link's angle from hanging down, theta2 the
     outer link's angle relative to the inner one; qvel their rates (rad/s). Both 0: hanging
     down; theta1 = pi, theta2 = 0: balanced upright with the tip 1 m above the pivot. -->
<mujoco model="pets_double_pendulum">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="RK4" gravity="0 0 -9.82"/>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <worldbody>
    <light pos="0 -1 3" dir="0 0.3 -1" diffuse="0.8 0.8 0.8"/>
    <camera name="side" pos="0 -4 0" xyaxes="1 0 0 0 0 1"/>
    <geom name="pivot" type="sphere" pos="0 0 0" size="0.03" rgba="0.3 0.3 0.7 1"/>
    <body name="inner" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 1 0"/>
      <geom name="inner" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.01" mass="0.5" rgba="0.7 0.7 0.1 1"/>
      <body name="outer" pos="0 0 -0.5">
        <joint name="elbow" type="hinge" axis="0 1 0"/>
        <geom name="outer" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.01" mass="0.5" rgba="0.1 0.7 0.7 1"/>
        <site name="tip" pos="0 0 -0.5" size="0.03" rgba="0.9 0.2 0.2 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
    <motor name="elbow" joint="elbow" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
