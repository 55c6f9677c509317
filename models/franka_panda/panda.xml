<!--
  Franka Emika Panda (FER) arm without hand, authored from published facts; see models/README.md.
  Body frames are the modified (Craig) DH frames of Franka's table:
    body i: pos = (a_{i-1}, -d_i sin(alpha_{i-1}), d_i cos(alpha_{i-1})), quat = RotX(alpha_{i-1}).
  Inertials: Gaz et al., RA-L 4(4) 2019 (CoM and inertia about the CoM in the DH link frame).
  Geometry: visual capsules only (contype = conaffinity = 0, no mass from geoms).
  Actuation: one torque motor per joint (gear 1), ctrlrange = published torque limits [Nm].
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>

  <default>
    <default class="panda">
      <!-- armature [kg m^2], damping [Nm s/rad], frictionloss [Nm]: defaults, overridable at load -->
      <joint axis="0 0 1" armature="0.1" damping="0.1" frictionloss="0"/>
      <geom type="capsule" contype="0" conaffinity="0" density="0" group="2" rgba="0.92 0.92 0.95 1"/>
      <site group="4" size="0.01"/>
      <motor ctrllimited="true"/>
      <default class="big_joint">
        <joint actuatorfrclimited="true" actuatorfrcrange="-87 87"/>
        <motor ctrlrange="-87 87"/>
      </default>
      <default class="small_joint">
        <joint actuatorfrclimited="true" actuatorfrcrange="-12 12"/>
        <motor ctrlrange="-12 12"/>
      </default>
      <default class="dark">
        <geom rgba="0.25 0.25 0.28 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <!-- link0 is welded to the world: its inertia never enters the dynamics (placeholder values) -->
      <inertial pos="0 0 0.05" mass="0.629769" diaginertia="0.0032 0.0039 0.0043"/>
      <geom name="link0_base" class="dark" fromto="0 0 0.02 0 0 0.22" size="0.07"/>
      <body name="link1" pos="0 0 0.333">
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1" class="big_joint" range="-2.8973 2.8973"/>
        <geom name="link1_shaft" fromto="0 0 -0.19 0 0 -0.02" size="0.06"/>
        <body name="link2" pos="0 0 0" quat="0.70710678118654757 -0.70710678118654746 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" class="big_joint" range="-1.7628 1.7628"/>
          <geom name="link2_joint" fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
          <geom name="link2_shaft" fromto="0 0 0 0 -0.2 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="0.70710678118654757 0.70710678118654746 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3" class="big_joint" range="-2.8973 2.8973"/>
            <geom name="link3_shaft" fromto="0 0 -0.12 0 0 -0.02" size="0.055"/>
            <geom name="link3_elbow" fromto="0 0 0 0.0825 0 0" size="0.055"/>
            <body name="link4" pos="0.0825 0 0" quat="0.70710678118654757 0.70710678118654746 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" class="big_joint" range="-3.0718 -0.0698"/>
              <geom name="link4_joint" class="dark" fromto="0 0 -0.06 0 0 0.06" size="0.056"/>
              <geom name="link4_elbow" fromto="0 0 0 -0.0825 0.08 0" size="0.055"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="0.70710678118654757 -0.70710678118654746 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" class="small_joint" range="-2.8973 2.8973"/>
                <geom name="link5_shaft" fromto="0 0 -0.26 0 0 -0.02" size="0.05"/>
                <geom name="link5_wrist" fromto="0 0.08 -0.1 0 0.08 0" size="0.035"/>
                <body name="link6" pos="0 0 0" quat="0.70710678118654757 0.70710678118654746 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" class="small_joint" range="-0.0175 3.7525"/>
                  <geom name="link6_joint" class="dark" fromto="0 0 -0.05 0 0 0.03" size="0.05"/>
                  <geom name="link6_arm" fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" quat="0.70710678118654757 0.70710678118654746 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" class="small_joint" range="-2.8973 2.8973"/>
                    <geom name="link7_shaft" class="dark" fromto="0 0 -0.03 0 0 0.08" size="0.045"/>
                    <!-- massless tool body at the flange (DH d = 0.107 m); the human holds the handle -->
                    <body name="flange" pos="0 0 0.107">
                      <site name="flange" pos="0 0 0"/>
                      <!-- handle: 5 cm beyond the flange; its frame is world-aligned at the home pose
                           (quat = R_home^T), so Cartesian errors and forces read in base axes there -->
                      <body name="handle" pos="0 0 0.05" quat="0 0.92387953251128674 -0.38268343236508978 0">
                        <site name="handle" pos="0 0 0" size="0.012"/>
                        <geom name="handle_grip" type="sphere" size="0.03" rgba="0.95 0.55 0.15 1" group="1"/>
                      </body>
                      <geom name="handle_stem" fromto="0 0 0 0 0 0.05" size="0.015" class="dark"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="actuator1" joint="joint1" class="big_joint"/>
    <motor name="actuator2" joint="joint2" class="big_joint"/>
    <motor name="actuator3" joint="joint3" class="big_joint"/>
    <motor name="actuator4" joint="joint4" class="big_joint"/>
    <motor name="actuator5" joint="joint5" class="small_joint"/>
    <motor name="actuator6" joint="joint6" class="small_joint"/>
    <motor name="actuator7" joint="joint7" class="small_joint"/>
  </actuator>
</mujoco>
