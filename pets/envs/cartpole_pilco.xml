<!-- Cart-pole of the PILCO reference scenario (Deisenroth & Rasmussen, 2011): pole 0.5 m,
     cart 0.5 kg, pole 0.5 kg (a point-like mass distribution is not assumed: a thin capsule),
     cart friction 0.1 N/(m/s), force within +-10 N.
     qpos = [x (m), theta (rad)], qvel = [x_dot (m/s), theta_dot (rad/s)]; theta = 0 hangs
     down, theta = pi is upright; the tip sits at (x - 0.5 sin theta, -0.5 cos theta). -->
<mujoco model="pets_cartpole_pilco">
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
    <camera name="side" pos="0 -4 0.2" xyaxes="1 0 0 0 0 1"/>
    <geom name="rail" type="capsule" fromto="-4 0 0 4 0 0" size="0.02" rgba="0.3 0.3 0.7 1"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" damping="0.1"/>
      <geom name="cart" type="box" size="0.15 0.08 0.06" mass="0.5" rgba="0.7 0.7 0.1 1"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.01" mass="0.5" rgba="0.1 0.7 0.7 1"/>
        <site name="tip" pos="0 0 -0.5" size="0.03" rgba="0.9 0.2 0.2 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slider" gear="1" ctrllimited="true" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
