<!--
  quadplan airframe: an X-configuration quadrotor with the AscTec Hummingbird's parameters
  (ETH Zurich RotorS `hummingbird.xacro`; see assets/README.md for every value and its source).

  Body frame: x forward, y left, z up (MuJoCo's). Rotors sit on the diagonals at arm length 0.17 m.
  Rotor order and spin (seen from above):
    1 front-right (+x,-y)  CCW    2 rear-left  (-x,+y)  CCW     <- one diagonal, same spin
    3 front-left  (+x,+y)  CW     4 rear-right (-x,-y)  CW      <- the other diagonal
  A CCW rotor's drag torque on the airframe is clockwise (-z): gear yaw term -k_m; CW rotors +k_m.
-->
<mujoco model="quadrotor">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.002" integrator="Euler" density="0" viscosity="0"/>

  <default>
    <default class="quadrotor">
      <geom mass="0" contype="1" conaffinity="1" friction="0.6 0.005 0.0001"/>
      <site group="5"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" rgba="0.5 0.5 0.5 0.15"/>
      </default>
      <default class="rotor">
        <!-- Thrust along body z through the rotor site; filter dynamics = first-order motor lag with
             the RotorS spin-up time constant (12.5 ms). ctrl and act are rotor thrusts in newtons. -->
        <general dyntype="filter" dynprm="0.0125" gaintype="fixed" gainprm="1" biastype="none"
                 ctrlrange="0 6.0033"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.15 0.15 0.17 1"/>
    <material name="arm" rgba="0.3 0.3 0.32 1"/>
    <material name="prop_ccw" rgba="0.85 0.2 0.15 0.55"/>
    <material name="prop_cw" rgba="0.15 0.35 0.85 0.55"/>
  </asset>

  <worldbody>
    <body name="quadrotor" pos="0 0 0.05" childclass="quadrotor">
      <freejoint name="root"/>
      <!-- RotorS hummingbird: 0.68 kg, I = diag(0.007, 0.007, 0.012) kg m^2 about the centre of mass. -->
      <inertial pos="0 0 0" mass="0.68" diaginertia="0.007 0.007 0.012"/>

      <geom name="hull" class="visual" type="box" size="0.05 0.05 0.03" material="frame"/>
      <geom name="arm_a" class="visual" type="capsule" fromto="0.1202 -0.1202 0 -0.1202 0.1202 0"
            size="0.008" material="arm"/>
      <geom name="arm_b" class="visual" type="capsule" fromto="0.1202 0.1202 0 -0.1202 -0.1202 0"
            size="0.008" material="arm"/>
      <geom name="prop1" class="visual" type="cylinder" pos="0.1202 -0.1202 0.012" size="0.1 0.003" material="prop_ccw"/>
      <geom name="prop2" class="visual" type="cylinder" pos="-0.1202 0.1202 0.012" size="0.1 0.003" material="prop_ccw"/>
      <geom name="prop3" class="visual" type="cylinder" pos="0.1202 0.1202 0.012" size="0.1 0.003" material="prop_cw"/>
      <geom name="prop4" class="visual" type="cylinder" pos="-0.1202 -0.1202 0.012" size="0.1 0.003" material="prop_cw"/>
      <geom name="nose" class="visual" type="sphere" pos="0.055 0 0" size="0.012" rgba="1 0.8 0 1"/>

      <!-- Collision shape: one flat cylinder whose radius (arm 0.17 + rotor 0.10 = 0.27 m) is the
           quad's radius used for clearance and for inflating obstacles. -->
      <geom name="collision" class="collision" type="cylinder" size="0.27 0.04"/>

      <site name="imu" pos="0 0 0"/>
      <site name="thrust1" pos="0.1202 -0.1202 0.012"/>
      <site name="thrust2" pos="-0.1202 0.1202 0.012"/>
      <site name="thrust3" pos="0.1202 0.1202 0.012"/>
      <site name="thrust4" pos="-0.1202 -0.1202 0.012"/>
    </body>
  </worldbody>

  <actuator>
    <!-- RotorS moment_constant k_m = 0.016 m: rotor drag torque = k_m * thrust. -->
    <general name="rotor1" class="rotor" site="thrust1" gear="0 0 1 0 0 -0.016"/>
    <general name="rotor2" class="rotor" site="thrust2" gear="0 0 1 0 0 -0.016"/>
    <general name="rotor3" class="rotor" site="thrust3" gear="0 0 1 0 0 0.016"/>
    <general name="rotor4" class="rotor" site="thrust4" gear="0 0 1 0 0 0.016"/>
  </actuator>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
    <framequat name="body_quat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <!-- Hovering at 1 m: each rotor carries m g / 4 = 0.68 * 9.81 / 4 = 1.6677 N. -->
    <key name="hover" qpos="0 0 1 1 0 0 0" act="1.6677 1.6677 1.6677 1.6677"
         ctrl="1.6677 1.6677 1.6677 1.6677"/>
  </keyframe>
</mujoco>
