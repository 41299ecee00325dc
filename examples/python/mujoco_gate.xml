<!--
  The swinging gate of docs/problem.md §2 and a Crazyflie-2.x-class quadrotor, for MuJoCo
  (examples/python/mujoco_gate.py flies highmpc's controllers in it). SI units, z up.

  QUADROTOR (body "quad", a free joint)
    mass   m = 0.027 kg (Crazyflie 2.0 with battery; Bitcraze's specification, and the
           <mass value="0.027"/> of gym-pybullet-drones' assets/cf2x.urdf, Panerati et al. 2021)
    inertia Ixx, Iyy, Izz = 1.395e-5, 1.436e-5, 2.173e-5 kg m^2 (J. Förster, "System
           Identification of the Crazyflie 2.0 Nano Quadrocopter", BSc thesis, ETH Zurich, 2015,
           the inertia chapter; cf2x.urdf rounds them to 1.4e-5, 1.4e-5, 2.17e-5)
    arm    l = 0.046 m, centre to rotor (Bitcraze: 92 mm motor to motor, diagonal), X
           configuration: rotors at (±a, ±a, 0), a = l/√2 = 0.03253 m
    rotor thrust   F = kF Ω²,  kF = 3.16e-10 N/rpm²      (Förster 2015; cf2x.urdf kf)
    rotor torque   Q = kM Ω²,  kM = 7.94e-12 N m/rpm²    (Förster 2015; cf2x.urdf km)
           so Q = (kM/kF) F = 0.025127 m · F: each actuator is a thrust force along the rotor's
           z axis and a yaw torque of ±0.025127 m per newton (the 6-vector "gear" of a site
           transmission: force x y z, torque x y z in the site frame).
    thrust-to-weight 2.25 (cf2x.urdf thrust2weight): per rotor F_max = 2.25 m g / 4 = 0.14899 N
           (Ω_max ≈ 21 700 rpm), the actuators' ctrlrange [0, 0.14899] N.
    motor lag: first order, time constant τ_m = 0.03 s, the actuators' dynamics
           (dyntype="filterexact", dynprm = τ_m): a brushed 7 mm coreless motor with a 45 mm
           propeller spins up in some tens of milliseconds; 0.03 s lies in the 0.02–0.05 s range
           reported for Crazyflie-class motors. MuJoCo integrates it (the actuator's "act").

  HOW THE MODEL'S INPUT BOUNDS MAP TO IT
    The paper's model commands the collective thrust per unit mass c ∈ [2, 20] m/s² and body
    rates |ω| ≤ 6 rad/s. Here c m is the sum of the four rotor forces: c = 20 m/s² is
    0.54 N, 90.6 % of the 0.596 N all four rotors give (c_max = 22.07 m/s², a thrust-to-weight
    of 2.25 against the model's 20/9.81 = 2.04). So the collective alone never saturates, but the
    torque the rate loop needs must come out of the remaining headroom: at c = 20 each rotor
    sits at 0.135 N of 0.149 N, leaving ±0.014 N per rotor (a roll/pitch acceleration of about
    ±130 rad/s² instead of the ±600 rad/s² at hover), and at c = 2 each rotor gives only
    0.0135 N, which it cannot undercut by more than that (the lower bound 0 N). Near both ends of
    the model's thrust range the real rotors saturate before the model's bounds do (the mixer
    in mujoco_gate.py clips each rotor to [0, F_max], and the body rates lag).
    Rotor drag is an option of mujoco_gate.py (--rotor-drag: an external force each rate-loop
    step, cf2x.urdf's drag_coeff_xy/z); not modelled: battery sag, ground effect, blade flapping
    moments, sensor noise and latency.

  THE GATE (body "gate" on hinge "gate_hinge", axis x, through the pivot (2, 0, 3))
    docs/problem.md's pendulum θ̈ = −(g/L) sin θ − (b/m) θ̇ with L = 2 m, m = 2 kg, b = 0.1 kg/s
    is a point mass m on a massless cord. Here the gate's mass m = 2 kg sits at L = 2 m below
    the pivot with a negligible inertia of its own (1e-6 kg m², 1.25e-7 of m L² = 8 kg m²): about
    the hinge, m L² θ̈ = −m g L sin θ − d θ̇, so the hinge damping is d = b L² = 0.4 N m s/rad.
    The hinge angle θ is the model's: a rotation by θ about +x takes (0, 0, −L) to
    (0, L sin θ, −L cos θ), the centre of docs/problem.md §2. The frame's geoms carry no mass
    (mass="0"), the opening is 1.0 m across the cord (y) by 0.5 m along it (z), the plane x = 2.
    Contacts are disabled: the pass test is geometric (as in highmpc), and a frame strike
    would end the flight anyway.
-->
<mujoco model="highmpc_swinging_gate">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="720" offheight="540"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0" mass="0"/>
    <default class="rotor">
      <general dyntype="filterexact" dynprm="0.03" gaintype="fixed" gainprm="1" biastype="none"
               ctrlrange="0 0.14899" ctrllimited="true"/>
    </default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".85 .85 .85" rgb2=".7 .7 .7"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".6 .75 .9" rgb2=".95 .95 1" width="64" height="64"/>
  </asset>
  <worldbody>
    <light pos="0 0 8" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="8 8 0.1" material="grid"/>
    <geom name="goal" type="sphere" pos="4 0 2" size="0.05" rgba="0.1 0.7 0.1 0.6"/>
    <geom name="pivot" type="sphere" pos="2 0 3" size="0.04" rgba="0.2 0.2 0.2 1"/>

    <body name="gate" pos="2 0 3">
      <joint name="gate_hinge" type="hinge" axis="1 0 0" damping="0.4" armature="0"
             frictionloss="0"/>
      <inertial pos="0 0 -2" mass="2" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="cord" type="capsule" fromto="0 0 0 0 0 -1.75" size="0.01" rgba=".3 .3 .3 1"/>
      <!-- the frame around the 1.0 m x 0.5 m opening centred at (0, 0, -2) -->
      <geom name="frame_top" type="box" pos="0 0 -1.725" size="0.02 0.55 0.025" rgba=".8 .3 .1 1"/>
      <geom name="frame_bottom" type="box" pos="0 0 -2.275" size="0.02 0.55 0.025" rgba=".8 .3 .1 1"/>
      <geom name="frame_left" type="box" pos="0 0.525 -2" size="0.02 0.025 0.3" rgba=".8 .3 .1 1"/>
      <geom name="frame_right" type="box" pos="0 -0.525 -2" size="0.02 0.025 0.3" rgba=".8 .3 .1 1"/>
      <site name="gate_centre" pos="0 0 -2" size="0.02"/>
    </body>

    <body name="quad" pos="-1 0 2">
      <freejoint name="quad_free"/>
      <inertial pos="0 0 0" mass="0.027" diaginertia="1.395e-5 1.436e-5 2.173e-5"/>
      <!-- drawn at 3x scale so that it shows in a 6 m scene; the geoms have no mass -->
      <geom name="hull" type="box" size="0.06 0.06 0.015" rgba=".1 .1 .1 1"/>
      <geom name="arm_a" type="capsule" fromto="-0.0976 -0.0976 0 0.0976 0.0976 0" size="0.008" rgba=".2 .2 .2 1"/>
      <geom name="arm_b" type="capsule" fromto="-0.0976 0.0976 0 0.0976 -0.0976 0" size="0.008" rgba=".2 .2 .2 1"/>
      <geom name="prop1" type="cylinder" pos="0.0976 -0.0976 0.01" size="0.07 0.003" rgba=".9 .1 .1 .6"/>
      <geom name="prop2" type="cylinder" pos="-0.0976 -0.0976 0.01" size="0.07 0.003" rgba=".2 .2 .9 .6"/>
      <geom name="prop3" type="cylinder" pos="-0.0976 0.0976 0.01" size="0.07 0.003" rgba=".2 .2 .9 .6"/>
      <geom name="prop4" type="cylinder" pos="0.0976 0.0976 0.01" size="0.07 0.003" rgba=".9 .1 .1 .6"/>
      <!-- rotors, X configuration, x forward: 1 front right (+a, -a), 2 rear right (-a, -a),
           3 rear left (-a, +a), 4 front left (+a, +a); diagonal pairs spin alike: the drag
           torque of 1 and 3 on the body is +z, that of 2 and 4 is -z (the actuators' gears). -->
      <site name="rotor1" pos="0.03253 -0.03253 0" size="0.005"/>
      <site name="rotor2" pos="-0.03253 -0.03253 0" size="0.005"/>
      <site name="rotor3" pos="-0.03253 0.03253 0" size="0.005"/>
      <site name="rotor4" pos="0.03253 0.03253 0" size="0.005"/>
      <site name="imu" pos="0 0 0" size="0.005"/>
    </body>
  </worldbody>
  <actuator>
    <general name="rotor1" class="rotor" site="rotor1" gear="0 0 1 0 0 0.025127"/>
    <general name="rotor2" class="rotor" site="rotor2" gear="0 0 1 0 0 -0.025127"/>
    <general name="rotor3" class="rotor" site="rotor3" gear="0 0 1 0 0 0.025127"/>
    <general name="rotor4" class="rotor" site="rotor4" gear="0 0 1 0 0 -0.025127"/>
  </actuator>
  <sensor>
    <gyro name="gyro" site="imu"/>
  </sensor>
</mujoco>
