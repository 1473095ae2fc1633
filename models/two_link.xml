<!--
  flexbench: a planar two-link arm in a vertical plane with an elastic joint at each joint

  Link i and rotor i hang off the tip of link i-1 (the world for i = 1): rotor 2 is carried by
  link 1, so the plant has the full rotor-link inertial coupling M[theta1, phi2] = J_m2 that
  Spong's reduced model (and the nominal model of the controllers) neglects. theta = 0 hangs down;
  both hinge axes are +y; theta2 and phi2 are measured relative to link 1.

  | joint i | link m (kg) | l (m) | com (m) | I_com (kg m^2) | B_l (N m s) | J_m (kg m^2) | B_m (N m s) | rotor mass (kg) | eps (rad/N m) | torque limit (N m) |
  |---------|-------------|-------|---------|----------------|-------------|--------------|-------------|-----------------|---------------|--------------------|
  | 1       | 1.0         | 1.0   | 0.5     | 1/12           | 0.2         | 1.0          | 1.0         | 2.0 (on world)  | 0.01          | 100                |
  | 2       | 0.5         | 0.8   | 0.4     | 0.5*0.8^2/12   | 0.1         | 0.3          | 0.3         | 1.0 (on link 1) | 0.01          | 50                 |

  Uniform rods; the rotors are 1:1 bodies whose inertia is the link-side (reflected) J_m.
  Naming contract: link{i}, rotor{i} (hinges and bodies), spring{i} (tendon phi_i - theta_i,
  stiffness 1/eps_i), motor{i} (torque on rotor{i}), tip{i} (site at the link tip).
  Same arm as flexbench.arm.build_chain with these parameters (tests/test_arm.py checks it).
-->
<mujoco model="two_link">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.8"/>
  <worldbody>
    <body name="link1">
      <joint name="link1" type="hinge" axis="0 1 0" damping="0.2"/>
      <inertial pos="0 0 -0.5" mass="1.0" diaginertia="0.0833333333333333 0.0833333333333333 1e-6"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0 0 -1" size="0.05"
            contype="0" conaffinity="0" mass="0" rgba="0.2 0.5 0.8 1"/>
      <site name="tip1" pos="0 0 -1"/>
      <body name="link2" pos="0 0 -1">
        <joint name="link2" type="hinge" axis="0 1 0" damping="0.1"/>
        <inertial pos="0 0 -0.4" mass="0.5" diaginertia="0.0266666666666667 0.0266666666666667 1e-6"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0 0 -0.8" size="0.04"
              contype="0" conaffinity="0" mass="0" rgba="0.2 0.5 0.8 1"/>
        <site name="tip2" pos="0 0 -0.8"/>
      </body>
      <body name="rotor2" pos="0 0 -1">
        <joint name="rotor2" type="hinge" axis="0 1 0" damping="0.3"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.3 0.3 0.3"/>
        <geom name="rotor2" type="cylinder" fromto="0 -0.1152 0 0 -0.0384 0" size="0.128"
              contype="0" conaffinity="0" mass="0" rgba="0.8 0.4 0.2 1"/>
      </body>
    </body>
    <body name="rotor1">
      <joint name="rotor1" type="hinge" axis="0 1 0" damping="1.0"/>
      <inertial pos="0 0 0" mass="2.0" diaginertia="1.0 1.0 1.0"/>
      <geom name="rotor1" type="cylinder" fromto="0 -0.144 0 0 -0.048 0" size="0.16"
            contype="0" conaffinity="0" mass="0" rgba="0.8 0.4 0.2 1"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="spring1" stiffness="100" springlength="0">
      <joint joint="rotor1" coef="1"/>
      <joint joint="link1" coef="-1"/>
    </fixed>
    <fixed name="spring2" stiffness="100" springlength="0">
      <joint joint="rotor2" coef="1"/>
      <joint joint="link2" coef="-1"/>
    </fixed>
  </tendon>
  <actuator>
    <motor name="motor1" joint="rotor1" gear="1" ctrlrange="-100 100"/>
    <motor name="motor2" joint="rotor2" gear="1" ctrlrange="-50 50"/>
  </actuator>
</mujoco>
