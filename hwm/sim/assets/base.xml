<!-- hwm tabletop world: table, floating parallel-jaw gripper, cameras, lights.
     Frame: table top at z = 0; +x points away from the agent-view camera ("back"), +y to the
     left. Fixtures and objects are added by hwm.sim.scene from the files in fixtures/ and objects/.
     The gripper's frame origin is the tool centre point (TCP) between the fingertips, so its
     joint positions (x, y, z, yaw) are the TCP pose in the world. -->
<mujoco model="hwm_tabletop">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" cone="elliptic" impratio="10" integrator="implicitfast"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="256" offheight="256" fovy="45"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
    <map znear="0.01" zfar="6"/>
    <rgba haze="0.6 0.65 0.7 1"/>
  </visual>
  <worldbody>
    <light name="top" directional="true" pos="0 0 2" dir="0.3 0.2 -1" castshadow="false"
           diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.35 0.36 0.38 1"
          contype="0" conaffinity="0"/>
    <body name="table">
      <geom name="table_top" type="box" pos="0 0 -0.025" size="0.42 0.55 0.025"
            rgba="0.62 0.48 0.33 1" friction="1 0.01 0.001"/>
      <geom name="table_leg" type="box" pos="0 0 -0.4" size="0.3 0.4 0.35"
            rgba="0.4 0.3 0.2 1" contype="0" conaffinity="0"/>
      <site name="table" type="box" pos="0 0 -0.005" size="0.42 0.55 0.005" rgba="0 0 0 0"/>
    </body>
    <camera name="agentview" pos="-0.62 -0.03 0.72" xyaxes="0 -1 0 0.7474 0 0.6644" fovy="48"/>

    <!-- Floating gripper: slide x, y, z and hinge yaw on position servos; gravity compensated. -->
    <body name="gripper" pos="0 0 0" gravcomp="1">
      <joint name="gripper_x" type="slide" axis="1 0 0" range="-0.40 0.40" damping="200" armature="1"/>
      <joint name="gripper_y" type="slide" axis="0 1 0" range="-0.50 0.50" damping="200" armature="1"/>
      <joint name="gripper_z" type="slide" axis="0 0 1" range="-0.01 0.55" damping="200" armature="1"/>
      <joint name="gripper_yaw" type="hinge" axis="0 0 1" range="-3.3 3.3" damping="3" armature="0.05"/>
      <site name="tcp" pos="0 0 0" size="0.004" rgba="1 0 0 0"/>
      <geom name="palm" type="box" pos="0 0 0.082" size="0.022 0.032 0.012" mass="0.3"
            rgba="0.25 0.25 0.28 1" contype="1" conaffinity="1"/>
      <geom name="wrist" type="cylinder" pos="0 0 0.115" size="0.02 0.022" mass="0.1"
            rgba="0.35 0.35 0.4 1" contype="0" conaffinity="0"/>
      <geom name="rail" type="box" pos="0 0 0.0965" size="0.008 0.068 0.0025" mass="0.01"
            rgba="0.5 0.5 0.55 1" contype="0" conaffinity="0"/>
      <camera name="wrist" pos="-0.035 0 0.062" xyaxes="0 -1 0 0.906 0 0.423" fovy="80"/>
      <!-- Finger pads: inner face at +-q from the centre line, so the opening is q_left + q_right. -->
      <body name="finger_left" gravcomp="1">
        <joint name="finger_left" type="slide" axis="0 1 0" range="0 0.055" damping="2" armature="0.01"/>
        <geom name="finger_left_pad" type="box" pos="0 0.006 0.035" size="0.012 0.006 0.035"
              mass="0.03" rgba="0.8 0.8 0.85 1" condim="4" friction="1.5 0.02 0.001"/>
        <geom name="finger_left_knuckle" type="box" pos="0 0.008 0.081" size="0.012 0.008 0.011"
              mass="0.01" rgba="0.3 0.3 0.33 1"/>
      </body>
      <body name="finger_right" gravcomp="1">
        <joint name="finger_right" type="slide" axis="0 -1 0" range="0 0.055" damping="2" armature="0.01"/>
        <geom name="finger_right_pad" type="box" pos="0 -0.006 0.035" size="0.012 0.006 0.035"
              mass="0.03" rgba="0.8 0.8 0.85 1" condim="4" friction="1.5 0.02 0.001"/>
        <geom name="finger_right_knuckle" type="box" pos="0 -0.008 0.081" size="0.012 0.008 0.011"
              mass="0.01" rgba="0.3 0.3 0.33 1"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>
  <equality>
    <joint name="finger_coupling" joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <position name="gripper_x" joint="gripper_x" kp="3000" ctrlrange="-0.40 0.40" forcerange="-300 300"/>
    <position name="gripper_y" joint="gripper_y" kp="3000" ctrlrange="-0.50 0.50" forcerange="-300 300"/>
    <position name="gripper_z" joint="gripper_z" kp="3000" ctrlrange="-0.01 0.55" forcerange="-300 300"/>
    <position name="gripper_yaw" joint="gripper_yaw" kp="30" ctrlrange="-3.3 3.3" forcerange="-20 20"/>
    <!-- Half-opening servo on the left finger; the right one follows through the equality. -->
    <position name="fingers" joint="finger_left" kp="400" ctrlrange="0 0.055" forcerange="-10 10"/>
  </actuator>
</mujoco>
