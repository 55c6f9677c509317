<!--
  The telerehabilitation testbed: two Panda arms side by side, both facing +x.
    patient/...   patient-side arm, base at world (0, -0.6, 0): tracks the reference x_r
    therapist/... therapist-side arm, base at world (0, +0.6, 0): reproduces the patient arm's motion
  Each controller works in its own base frame (x_base = x_world - base offset; bases are not rotated).
  The Cartesian spring-dampers of both controllers are MuJoCo site actuators (handle site relative
  to a mocap target site, unit gears in the target frame), gainprm = 1, biasprm = (0, -K, -D):
  force = ctrl - K length - D velocity, so with ctrl = D * xdot_d this is exactly
  f = K (x_d - x) + D (xdot_d - xdot) (baseline 2 adds its transmitted force to ctrl).
  control/scene.py (set_impedance_gains) rewrites K, D at run time in the same form; the values
  below are the paper's K_P/D_P and K_Th/D_Th.
  Contacts are off: arm geoms have contype = conaffinity = 0.
-->
<mujoco model="telerehab_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <statistic center="0.4 0 0.4" extent="1.2"/>
  <visual>
    <global azimuth="200" elevation="-25"/>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3"/>
  </visual>

  <asset>
    <model name="panda" file="franka_panda/panda.xml"/>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.84 0.86" rgb2="0.74 0.76 0.78"/>
    <material name="grid" texture="grid" texrepeat="6 6" reflectance="0.05"/>
  </asset>

  <default>
    <default class="impedance">
      <general gaintype="fixed" biastype="affine" ctrllimited="false"/>
    </default>
  </default>

  <worldbody>
    <light pos="0.4 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="grid" contype="0" conaffinity="0"/>
    <frame name="patient_base" pos="0 -0.6 0">
      <attach model="panda" body="link0" prefix="patient/"/>
    </frame>
    <frame name="therapist_base" pos="0 0.6 0">
      <attach model="panda" body="link0" prefix="therapist/"/>
    </frame>
    <!-- Cartesian set-points, written by the controllers every step (world frame) -->
    <body name="patient_target" mocap="true" pos="0.307 -0.6 0.540">
      <site name="patient_target" size="0.008" rgba="0.1 0.3 0.9 0.6" group="3"/>
    </body>
    <body name="therapist_target" mocap="true" pos="0.307 0.6 0.540">
      <site name="therapist_target" size="0.008" rgba="0.1 0.3 0.9 0.6" group="3"/>
    </body>
  </worldbody>

  <actuator>
    <!-- patient side: K_P = diag(200,200,1000,50,50,50), D_P = diag(10,10,57,13,13,13) -->
    <general name="patient/imp_x"  class="impedance" site="patient/handle" refsite="patient_target" gear="1 0 0 0 0 0" gainprm="1" biasprm="0 -200 -10"/>
    <general name="patient/imp_y"  class="impedance" site="patient/handle" refsite="patient_target" gear="0 1 0 0 0 0" gainprm="1" biasprm="0 -200 -10"/>
    <general name="patient/imp_z"  class="impedance" site="patient/handle" refsite="patient_target" gear="0 0 1 0 0 0" gainprm="1" biasprm="0 -1000 -57"/>
    <general name="patient/imp_rx" class="impedance" site="patient/handle" refsite="patient_target" gear="0 0 0 1 0 0" gainprm="1" biasprm="0 -50 -13"/>
    <general name="patient/imp_ry" class="impedance" site="patient/handle" refsite="patient_target" gear="0 0 0 0 1 0" gainprm="1" biasprm="0 -50 -13"/>
    <general name="patient/imp_rz" class="impedance" site="patient/handle" refsite="patient_target" gear="0 0 0 0 0 1" gainprm="1" biasprm="0 -50 -13"/>
    <!-- therapist side: K_Th = diag(800,800,800,50,50,50), D_Th = diag(51,51,51,13,13,13) -->
    <general name="therapist/imp_x"  class="impedance" site="therapist/handle" refsite="therapist_target" gear="1 0 0 0 0 0" gainprm="1" biasprm="0 -800 -51"/>
    <general name="therapist/imp_y"  class="impedance" site="therapist/handle" refsite="therapist_target" gear="0 1 0 0 0 0" gainprm="1" biasprm="0 -800 -51"/>
    <general name="therapist/imp_z"  class="impedance" site="therapist/handle" refsite="therapist_target" gear="0 0 1 0 0 0" gainprm="1" biasprm="0 -800 -51"/>
    <general name="therapist/imp_rx" class="impedance" site="therapist/handle" refsite="therapist_target" gear="0 0 0 1 0 0" gainprm="1" biasprm="0 -50 -13"/>
    <general name="therapist/imp_ry" class="impedance" site="therapist/handle" refsite="therapist_target" gear="0 0 0 0 1 0" gainprm="1" biasprm="0 -50 -13"/>
    <general name="therapist/imp_rz" class="impedance" site="therapist/handle" refsite="therapist_target" gear="0 0 0 0 0 1" gainprm="1" biasprm="0 -50 -13"/>
  </actuator>

  <keyframe>
    <key name="home"
         qpos="0 -0.785 0 -2.356 0 1.571 0.785  0 -0.785 0 -2.356 0 1.571 0.785"
         mpos="0.30702 -0.6 0.54027  0.30702 0.6 0.54027"
         mquat="1 0 0 0  1 0 0 0"/>
  </keyframe>
</mujoco>
