<!--
  flexbench test fixture: the single link of models/single_link.xml with k = 50 N m/rad
  (parameters corrected in docs/models.md).

    link:   J_l theta'' + B_l theta' + (m g l / 2) sin(theta) = psi      (theta = 0 hangs down)
    motor:  J_m phi''   + B_m phi'                          = -psi + tau
    spring: psi = k (phi - theta),   k = 1 / eps

  | quantity                 | value      | MJCF element                                   |
  |--------------------------|------------|------------------------------------------------|
  | m, l (uniform rod)       | 0.1 kg, 3 m| body link1: mass, site tip1 at l               |
  | J_l about the joint      | 0.3 kg m^2 | I_com,yy = m l^2 / 12 = 0.075 at z = -l/2      |
  | B_l                      | 0.36 N m s | joint link1 damping                            |
  | g                        | 9.8 m/s^2  | option gravity  (m g l / 2 = 1.47 N m)         |
  | J_m                      | 4 kg m^2   | body rotor1 inertia about y                    |
  | B_m                      | 1.5 N m s  | joint rotor1 damping                           |
  | k = 1/eps, eps = 0.02    | 50 N m/rad | tendon spring1 stiffness (L = phi - theta)     |
  | torque limit             | 50 N m     | actuator motor1 ctrlrange                      |

  Naming contract (joint i from 1): link hinge and body `link{i}`, rotor hinge and body
  `rotor{i}`, spring tendon `spring{i}`, motor actuator `motor{i}`, link tip site `tip{i}`.
  Angles in rad, torques in N m. RK4 at 1 ms: with zero-order-hold control at the physics
  rate this is the exact sampled plant (docs/models.md).
-->
<mujoco model="fixture_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.8"/>
  <worldbody>
    <body name="link1">
      <joint name="link1" type="hinge" axis="0 1 0" damping="0.36"/>
      <inertial pos="0 0 -1.5" mass="0.1" diaginertia="0.075 0.075 1e-6"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0 0 -3" size="0.05"
            contype="0" conaffinity="0" mass="0" rgba="0.2 0.5 0.8 1"/>
      <site name="tip1" pos="0 0 -3"/>
    </body>
    <body name="rotor1">
      <joint name="rotor1" type="hinge" axis="0 1 0" damping="1.5"/>
      <inertial pos="0 0 0" mass="1" diaginertia="4 4 4"/>
      <geom name="rotor1" type="cylinder" fromto="0 -0.3 0 0 -0.1 0" size="0.25"
            contype="0" conaffinity="0" mass="0" rgba="0.8 0.4 0.2 1"/>
    </body>
  </worldbody>
  <tendon>
    <!-- L = phi - theta; the tendon force -k L acts as +k(phi-theta) on the link
         and -k(phi-theta) on the rotor -->
    <fixed name="spring1" stiffness="50" springlength="0">
      <joint joint="rotor1" coef="1"/>
      <joint joint="link1" coef="-1"/>
    </fixed>
  </tendon>
  <actuator>
    <motor name="motor1" joint="rotor1" gear="1" ctrlrange="-50 50"/>
  </actuator>
</mujoco>
