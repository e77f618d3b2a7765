<!--
  Kinova Gen3 7-DoF, written from Kinova's public kinematic and inertial figures (kortex_description,
  BSD-3-Clause). The single source of truth for the robot: MuJoCo simulates it and pinocchio builds the
  controller's model from it.

  - Seven hinge joints about each body's local z; limited joints carry Kinova's ranges.
  - One torque motor per joint with gear 1 and no torque limit (the paper's Assumption 1). Each motor
    stores the Gen3 actuator's torque limit as its forcerange, NOT enforced (forcelimited="false"); the
    plant option `--torque-limits gen3` (app/world/plant.py) switches the clamp on. See the actuator section.
  - Zero damping, armature and friction so that the plant equals the controller's model.
  - Arm geoms are Kinova's link meshes (meshes/, BSD-3-Clause, decimated by scripts/make_meshes.py), visual
    only: no collisions (contype/conaffinity 0), no mass (density 0; the inertials are explicit), group 2.
    Contacts would be forces the controller's rigid-body model does not know about. Each mesh is in its
    link's frame, which is the body's frame here (no offset).
  - Site "tool": the task point, 0.13 m beyond the flange along the flange's z axis.
-->
<mujoco model="kinova_gen3">
  <compiler angle="radian" autolimits="true" meshdir="meshes"/>
  <option timestep="0.001" integrator="Euler"/>

  <default>
    <default class="gen3">
      <joint axis="0 0 1" damping="0" armature="0" frictionloss="0"/>
      <geom type="mesh" contype="0" conaffinity="0" group="2" density="0" rgba="0.75 0.76 0.78 1"/>
      <motor ctrllimited="false" gear="1"/>
    </default>
  </default>

  <asset>
    <mesh name="base_link" file="base_link.obj"/>
    <mesh name="shoulder_link" file="shoulder_link.obj"/>
    <mesh name="half_arm_1_link" file="half_arm_1_link.obj"/>
    <mesh name="half_arm_2_link" file="half_arm_2_link.obj"/>
    <mesh name="forearm_link" file="forearm_link.obj"/>
    <mesh name="spherical_wrist_1_link" file="spherical_wrist_1_link.obj"/>
    <mesh name="spherical_wrist_2_link" file="spherical_wrist_2_link.obj"/>
    <mesh name="bracelet_link" file="bracelet_link.obj"/>
  </asset>

  <worldbody>
    <body name="base_link" childclass="gen3">
      <inertial pos="-0.000648 -0.000166 0.084487" quat="0.999294 0.00139618 -0.0118387 0.035636"
                mass="1.697" diaginertia="0.00462407 0.00449437 0.00207755"/>
      <geom name="base" mesh="base_link"/>

      <body name="shoulder_link" pos="0 0 0.15643" quat="0 1 0 0">
        <inertial pos="-2.3e-05 -0.010364 -0.07336" quat="0.707051 0.0451246 -0.0453544 0.704263"
                  mass="1.3773" diaginertia="0.00488868 0.00457 0.00135132"/>
        <joint name="joint_1"/>
        <geom name="shoulder" mesh="shoulder_link"/>

        <body name="half_arm_1_link" pos="0 0.005375 -0.12838" quat="1 1 0 0">
          <inertial pos="-4.4e-05 -0.09958 -0.013278" quat="0.482348 0.516286 -0.516862 0.483366"
                    mass="1.1636" diaginertia="0.0113017 0.011088 0.00102532"/>
          <joint name="joint_2" range="-2.24 2.24"/>
          <geom name="half_arm_1" mesh="half_arm_1_link"/>

          <body name="half_arm_2_link" pos="0 -0.21038 -0.006375" quat="1 -1 0 0">
            <inertial pos="-4.4e-05 -0.006641 -0.117892" quat="0.706144 0.0213722 -0.0209128 0.707437"
                      mass="1.1636" diaginertia="0.0111633 0.010932 0.00100671"/>
            <joint name="joint_3"/>
            <geom name="half_arm_2" mesh="half_arm_2_link"/>

            <body name="forearm_link" pos="0 0.006375 -0.21038" quat="1 1 0 0">
              <inertial pos="-1.8e-05 -0.075478 -0.015006" quat="0.483678 0.515961 -0.515859 0.483455"
                        mass="0.9302" diaginertia="0.00834839 0.008147 0.000598606"/>
              <joint name="joint_4" range="-2.57 2.57"/>
              <geom name="forearm" mesh="forearm_link"/>

              <body name="spherical_wrist_1_link" pos="0 -0.20843 -0.006375" quat="1 -1 0 0">
                <inertial pos="1e-06 -0.009432 -0.063883" quat="0.703558 0.0707492 -0.0707492 0.703558"
                          mass="0.6781" diaginertia="0.00165901 0.001596 0.000346988"/>
                <joint name="joint_5"/>
                <geom name="wrist_1" mesh="spherical_wrist_1_link"/>

                <body name="spherical_wrist_2_link" pos="0 0.00017505 -0.10593" quat="1 1 0 0">
                  <inertial pos="1e-06 -0.045483 -0.00965" quat="0.44426 0.550121 -0.550121 0.44426"
                            mass="0.6781" diaginertia="0.00170087 0.001641 0.00035013"/>
                  <joint name="joint_6" range="-2.09 2.09"/>
                  <geom name="wrist_2" mesh="spherical_wrist_2_link"/>

                  <body name="bracelet_link" pos="0 -0.10593 -0.00017505" quat="1 -1 0 0">
                    <inertial pos="0.000281 0.011402 -0.029798" quat="0.394358 0.596779 -0.577293 0.393789"
                              mass="0.5" diaginertia="0.000657336 0.000587019 0.000320645"/>
                    <joint name="joint_7"/>
                    <geom name="bracelet" mesh="bracelet_link"/>
                    <!-- A block standing in for a gripper, between the flange and the tool point. -->
                    <geom name="gripper" type="box" size="0.025 0.035 0.04" pos="0 0 -0.105"
                          rgba="0.16 0.17 0.19 1"/>
                    <!-- The flange (Kinova's end_effector_link) sits at z = -0.061525 with its z axis pointing
                         out of the arm (quat 0 1 0 0); the tool point is 0.13 m further along it. -->
                    <site name="tool" pos="0 0 -0.191525" quat="0 1 0 0" size="0.01" rgba="1 0.5 0 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!--
    Torque limits of the Gen3 7-DoF actuators: four large actuators (joints 1-4) and three small ones
    (joints 5-7), 39 N·m and 9 N·m. Source: Kinova's own robot description, kortex_description
    (arms/gen3/7dof/urdf, BSD-3-Clause), whose joints carry <limit effort="39"> on joints 1-4 and
    effort="9" on joints 5-7 - the figures Kinova's ROS driver works with, which is why they are used here.
    Other published figures differ: the Gen3 user guide's actuator safety table lists higher
    fault-trip torque thresholds (a protection limit, not a working one), and robosuite's kinova3 model
    uses 32 N·m on joints 1-5 and 13 N·m on joints 6-7 (it counts joint 5 as large, which the Gen3's
    hardware does not: its wrist has three small actuators).
    forcelimited="false": stored, not enforced, so that by default the plant has no torque limit.
  -->
  <actuator>
    <motor name="joint_1" joint="joint_1" class="gen3" forcelimited="false" forcerange="-39 39"/>
    <motor name="joint_2" joint="joint_2" class="gen3" forcelimited="false" forcerange="-39 39"/>
    <motor name="joint_3" joint="joint_3" class="gen3" forcelimited="false" forcerange="-39 39"/>
    <motor name="joint_4" joint="joint_4" class="gen3" forcelimited="false" forcerange="-39 39"/>
    <motor name="joint_5" joint="joint_5" class="gen3" forcelimited="false" forcerange="-9 9"/>
    <motor name="joint_6" joint="joint_6" class="gen3" forcelimited="false" forcerange="-9 9"/>
    <motor name="joint_7" joint="joint_7" class="gen3" forcelimited="false" forcerange="-9 9"/>
  </actuator>
</mujoco>
