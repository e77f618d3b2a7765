<!-- panda: robosuite 1.5.2's model converted by scripts/import_robosuite.py (damping, friction and armature removed; one torque motor a joint, limits stored, not enforced). -->
<mujoco model="panda">
  <compiler angle="radian" />
  <asset>
    <mesh name="link0" file="meshes/link0.obj" />
    <mesh name="link1" file="meshes/link1.obj" />
    <mesh name="link2" file="meshes/link2.obj" />
    <mesh name="link3" file="meshes/link3.obj" />
    <mesh name="link4" file="meshes/link4.obj" />
    <mesh name="link5" file="meshes/link5.obj" />
    <mesh name="link6" file="meshes/link6.obj" />
    <mesh name="link7" file="meshes/link7.obj" />
  </asset>
  <worldbody>
    <body name="base" pos="0 0 0">
      <inertial diaginertia="0 0 0" mass="0" pos="0 0 0" />
      <body name="link0" pos="0 0 0">
        <inertial pos="0 0 0.05" mass="4" diaginertia="0.4 0.4 0.4" />
        <body name="link1" pos="0 0 0.333">
          <inertial pos="0 0 -0.07" mass="3" diaginertia="0.3 0.3 0.3" />
          <joint name="joint1" pos="0 0 0" axis="0 0 1" limited="true" range="-2.8973 2.8973" />
          <body name="link2" pos="0 0 0" quat="0.707107 -0.707107 0 0">
            <inertial pos="0 -0.1 0" mass="3" diaginertia="0.3 0.3 0.3" />
            <joint name="joint2" pos="0 0 0" axis="0 0 1" limited="true" range="-1.7628 1.7628" />
            <body name="link3" pos="0 -0.316 0" quat="0.707107 0.707107 0 0">
              <inertial pos="0.04 0 -0.05" mass="2" diaginertia="0.2 0.2 0.2" />
              <joint name="joint3" pos="0 0 0" axis="0 0 1" limited="true" range="-2.8973 2.8973" />
              <body name="link4" pos="0.0825 0 0" quat="0.707107 0.707107 0 0">
                <inertial pos="-0.04 0.05 0" mass="2" diaginertia="0.2 0.2 0.2" />
                <joint name="joint4" pos="0 0 0" axis="0 0 1" limited="true" range="-3.0718 -0.0698" />
                <body name="link5" pos="-0.0825 0.384 0" quat="0.707107 -0.707107 0 0">
                  <inertial pos="0 0 -0.15" mass="2" diaginertia="0.2 0.2 0.2" />
                  <joint name="joint5" pos="0 0 0" axis="0 0 1" limited="true" range="-2.8973 2.8973" />
                  <body name="link6" pos="0 0 0" quat="0.707107 0.707107 0 0">
                    <inertial pos="0.06 0 0" mass="1.5" diaginertia="0.1 0.1 0.1" />
                    <joint name="joint6" pos="0 0 0" axis="0 0 1" limited="true" range="-0.0175 3.7525" />
                    <body name="link7" pos="0.088 0 0" quat="0.707107 0.707107 0 0">
                      <inertial pos="0 0 0.08" mass="0.5" diaginertia="0.05 0.05 0.05" />
                      <joint name="joint7" pos="0 0 0" axis="0 0 1" limited="true" range="-2.8973 2.8973" />
                      <body name="right_hand" pos="0 0 0.1065" quat="0.924 0 0 -0.383">
                        <inertial pos="0 0 0" mass="0.5" diaginertia="0.05 0.05 0.05" />
                        <site name="tool" pos="0 0 0" size="0.01" rgba="1 0.5 0 1" />
                      </body>
                      <geom type="mesh" mesh="link7" group="2" contype="0" conaffinity="0" rgba="0.82 0.84 0.86 1" />
                    </body>
                    <geom type="mesh" mesh="link6" group="2" contype="0" conaffinity="0" rgba="0.82 0.84 0.86 1" />
                  </body>
                  <geom type="mesh" mesh="link5" group="2" contype="0" conaffinity="0" rgba="0.82 0.84 0.86 1" />
                </body>
                <geom type="mesh" mesh="link4" group="2" contype="0" conaffinity="0" rgba="0.82 0.84 0.86 1" />
              </body>
              <geom type="mesh" mesh="link3" group="2" contype="0" conaffinity="0" rgba="0.82 0.84 0.86 1" />
            </body>
            <geom type="mesh" mesh="link2" group="2" contype="0" conaffinity="0" rgba="0.82 0.84 0.86 1" />
          </body>
          <geom type="mesh" mesh="link1" group="2" contype="0" conaffinity="0" rgba="0.82 0.84 0.86 1" />
        </body>
        <geom type="mesh" mesh="link0" group="2" contype="0" conaffinity="0" rgba="0.82 0.84 0.86 1" />
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="joint1" joint="joint1" gear="1" forcelimited="false" forcerange="-87 87" />
    <motor name="joint2" joint="joint2" gear="1" forcelimited="false" forcerange="-87 87" />
    <motor name="joint3" joint="joint3" gear="1" forcelimited="false" forcerange="-87 87" />
    <motor name="joint4" joint="joint4" gear="1" forcelimited="false" forcerange="-87 87" />
    <motor name="joint5" joint="joint5" gear="1" forcelimited="false" forcerange="-12 12" />
    <motor name="joint6" joint="joint6" gear="1" forcelimited="false" forcerange="-12 12" />
    <motor name="joint7" joint="joint7" gear="1" forcelimited="false" forcerange="-12 12" />
  </actuator>
</mujoco>
