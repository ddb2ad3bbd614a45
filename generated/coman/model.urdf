<?xml version="1.0"?>
<!--
  coman: the lumped model of generated/coman, made by hddp codegen (format 3); do not edit.
  Command: scripts/codegen generate coman
  Input: models/coman.urdf (sha256 13fc4acf8e993b0e34c2fede3a9ecef29b9fd6185b1a4ad3442bae959217c59f), read with Pinocchio 4.1.0.
-->
<robot name="coman">
  <link name="world"/>
  <joint name="WaistLat" type="revolute">
    <origin xyz="0.020281504 0 0.11912053" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="DWL"/>
    <axis xyz="0.939692620787039 0 0.342020143322562"/>
    <limit lower="-0.5236" upper="0.5235" effort="50" velocity="4"/>
  </joint>
  <link name="DWL">
    <inertial>
      <origin xyz="0.00042999707 -0.0097650317 0.033011157" rpy="0 0 0"/>
      <mass value="0.54588774"/>
      <inertia ixx="0.00097126578" ixy="-7.2101244e-07" ixz="1.1440119e-06" iyy="0.00074686706" iyz="-0.00017450917" izz="0.00062196235"/>
    </inertial>
  </link>
  <joint name="WaistSag" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="DWL"/>
    <child link="DWS"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.3491" upper="0.8727" effort="50" velocity="4"/>
  </joint>
  <link name="DWS">
    <inertial>
      <origin xyz="-0.0021273416 0.0033575235 -0.0010076896" rpy="0 0 0"/>
      <mass value="0.75398402"/>
      <inertia ixx="0.00034093348" ixy="-6.2120042e-06" ixz="-1.3863473e-06" iyy="0.00039581916" iyz="1.443019e-06" izz="0.00037449753"/>
    </inertial>
  </link>
  <joint name="WaistYaw" type="revolute">
    <origin xyz="0 0 0.04749999" rpy="0 0 0"/>
    <parent link="DWS"/>
    <child link="DWYTorso"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.3963" upper="1.3962" effort="50" velocity="4"/>
  </joint>
  <link name="DWYTorso">
    <inertial>
      <origin xyz="-0.0358501 1.8286043e-05 0.117557148" rpy="0 0 0"/>
      <mass value="6.3617175"/>
      <inertia ixx="0.034089342" ixy="-9.8308572e-06" ixz="-0.0007564929" iyy="0.030117357" iyz="6.2443771e-06" izz="0.025296582"/>
    </inertial>
  </link>
  <joint name="LShSag" type="revolute">
    <origin xyz="-0.014976504 0.0825 0.15770847" rpy="0 0 0"/>
    <parent link="DWYTorso"/>
    <child link="LShp"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.4034" upper="1.6581" effort="50" velocity="4"/>
  </joint>
  <link name="LShp">
    <inertial>
      <origin xyz="0.0099500565 0.038682024 0.00016446924" rpy="0 0 0"/>
      <mass value="0.56782202"/>
      <inertia ixx="0.00078337456" ixy="-0.00019035768" ixz="-3.0037676e-06" iyy="0.00063399921" iyz="-4.3840774e-06" izz="0.001008054"/>
    </inertial>
  </link>
  <joint name="LShLat" type="revolute">
    <origin xyz="0 0.0733 0" rpy="0 0 0"/>
    <parent link="LShp"/>
    <child link="LShr"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.31415" upper="2.094" effort="50" velocity="4"/>
  </joint>
  <link name="LShr">
    <inertial>
      <origin xyz="-0.0038936743 -2.2022151e-06 -0.0048616005" rpy="0 0 0"/>
      <mass value="0.77683752"/>
      <inertia ixx="0.00045812904" ixy="2.4111086e-07" ixz="9.2521185e-06" iyy="0.00043089204" iyz="4.721695e-07" izz="0.00034174855"/>
    </inertial>
  </link>
  <joint name="LShYaw" type="revolute">
    <origin xyz="0 0 -0.04480847" rpy="0 0 0"/>
    <parent link="LShr"/>
    <child link="LShy"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5708" upper="1.5708" effort="50" velocity="4"/>
  </joint>
  <link name="LShy">
    <inertial>
      <origin xyz="0.0022714213 0.0071091517 -0.057455221" rpy="0 0 0"/>
      <mass value="1.0462304"/>
      <inertia ixx="0.0030934574" ixy="-6.6702837e-05" ixz="0.00030222291" iyy="0.0029181573" iyz="0.00052663661" izz="0.00080830389"/>
    </inertial>
  </link>
  <joint name="LElbj" type="revolute">
    <origin xyz="0.015 0 -0.13519153" rpy="0 0 0"/>
    <parent link="LShy"/>
    <child link="LElb"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3562" upper="0" effort="50" velocity="4"/>
  </joint>
  <link name="LElb">
    <inertial>
      <origin xyz="-0.00486569324849485 0.000660324635762043 -0.0402808069622176" rpy="0 0 0"/>
      <mass value="0.89606933"/>
      <inertia ixx="0.00425726541503793" ixy="-2.22737242217926e-06" ixz="-0.000367137839945155" iyy="0.00434715799954876" iyz="-2.12396126861444e-05" izz="0.000297609866328909"/>
    </inertial>
  </link>
  <joint name="RShSag" type="revolute">
    <origin xyz="-0.014976504 -0.0825 0.15770847" rpy="0 0 0"/>
    <parent link="DWYTorso"/>
    <child link="RShp"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.4034" upper="1.6581" effort="50" velocity="4"/>
  </joint>
  <link name="RShp">
    <inertial>
      <origin xyz="0.0099500565 -0.038682024 0.00016446924" rpy="0 0 0"/>
      <mass value="0.56782202"/>
      <inertia ixx="0.00078337456" ixy="0.00019035768" ixz="-3.0037676e-06" iyy="0.00063399921" iyz="4.3840774e-06" izz="0.001008054"/>
    </inertial>
  </link>
  <joint name="RShLat" type="revolute">
    <origin xyz="0 -0.0733 0" rpy="0 0 0"/>
    <parent link="RShp"/>
    <child link="RShr"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.094" upper="0.31415" effort="50" velocity="4"/>
  </joint>
  <link name="RShr">
    <inertial>
      <origin xyz="-0.0038936743 2.2022151e-06 -0.0048616005" rpy="0 0 0"/>
      <mass value="0.77683752"/>
      <inertia ixx="0.00045812904" ixy="-2.4111086e-07" ixz="9.2521185e-06" iyy="0.00043089204" iyz="-4.721695e-07" izz="0.00034174855"/>
    </inertial>
  </link>
  <joint name="RShYaw" type="revolute">
    <origin xyz="0 0 -0.04480847" rpy="0 0 0"/>
    <parent link="RShr"/>
    <child link="RShy"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5708" upper="1.5708" effort="50" velocity="4"/>
  </joint>
  <link name="RShy">
    <inertial>
      <origin xyz="0.0022714213 -0.0071091517 -0.057455221" rpy="0 0 0"/>
      <mass value="1.0462304"/>
      <inertia ixx="0.0030934574" ixy="6.6702837e-05" ixz="0.00030222291" iyy="0.0029181573" iyz="-0.00052663661" izz="0.00080830389"/>
    </inertial>
  </link>
  <joint name="RElbj" type="revolute">
    <origin xyz="0.015 0 -0.13519153" rpy="0 0 0"/>
    <parent link="RShy"/>
    <child link="RElb"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3562" upper="0" effort="50" velocity="4"/>
  </joint>
  <link name="RElb">
    <inertial>
      <origin xyz="-0.00486569324849485 -0.000660324635762043 -0.0402808069622176" rpy="0 0 0"/>
      <mass value="0.89606933"/>
      <inertia ixx="0.00425726541503793" ixy="2.22737242217926e-06" ixz="-0.000367137839945155" iyy="0.00434715799954876" iyz="2.12396126861444e-05" izz="0.000297609866328909"/>
    </inertial>
  </link>
  <joint name="LAnkLat" type="fixed">
    <origin xyz="0 0.0726 -0.4268" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="LFootmot"/>
  </joint>
  <link name="LFootmot"/>
  <joint name="LAnkSag" type="fixed">
    <origin xyz="0 0.0726 -0.4268" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="LFoot"/>
  </joint>
  <link name="LFoot"/>
  <joint name="LHipLat" type="fixed">
    <origin xyz="0 0.0726 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="LThighUpLeg"/>
  </joint>
  <link name="LThighUpLeg"/>
  <joint name="LHipSag" type="fixed">
    <origin xyz="0 0.023 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="LHipMot"/>
  </joint>
  <link name="LHipMot"/>
  <joint name="LHipYaw" type="fixed">
    <origin xyz="0 0.0726 -0.1024" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="LThighLowLeg"/>
  </joint>
  <link name="LThighLowLeg"/>
  <joint name="LKneeSag" type="fixed">
    <origin xyz="0 0.0726 -0.2258" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="LLowLeg"/>
  </joint>
  <link name="LLowLeg"/>
  <joint name="RAnkLat" type="fixed">
    <origin xyz="0 -0.0726 -0.4268" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="RFootmot"/>
  </joint>
  <link name="RFootmot"/>
  <joint name="RAnkSag" type="fixed">
    <origin xyz="0 -0.0726 -0.4268" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="RFoot"/>
  </joint>
  <link name="RFoot"/>
  <joint name="RHipLat" type="fixed">
    <origin xyz="0 -0.0726 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="RThighUpLeg"/>
  </joint>
  <link name="RThighUpLeg"/>
  <joint name="RHipSag" type="fixed">
    <origin xyz="0 -0.023 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="RHipMot"/>
  </joint>
  <link name="RHipMot"/>
  <joint name="RHipYaw" type="fixed">
    <origin xyz="0 -0.0726 -0.1024" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="RThighLowLeg"/>
  </joint>
  <link name="RThighLowLeg"/>
  <joint name="RKneeSag" type="fixed">
    <origin xyz="0 -0.0726 -0.2258" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="RLowLeg"/>
  </joint>
  <link name="RLowLeg"/>
  <joint name="LForearmPlate" type="fixed">
    <origin xyz="-0.015 0 -0.05" rpy="0 0 0"/>
    <parent link="LElb"/>
    <child link="LForearm"/>
  </joint>
  <link name="LForearm"/>
  <joint name="l_wrist_joint" type="fixed">
    <origin xyz="-0.015 0 -0.22" rpy="0 0 0"/>
    <parent link="LElb"/>
    <child link="l_wrist"/>
  </joint>
  <link name="l_wrist"/>
  <joint name="RForearmPlate" type="fixed">
    <origin xyz="-0.015 0 -0.05" rpy="0 0 0"/>
    <parent link="RElb"/>
    <child link="RForearm"/>
  </joint>
  <link name="RForearm"/>
  <joint name="r_wrist_joint" type="fixed">
    <origin xyz="-0.015 0 -0.22" rpy="0 0 0"/>
    <parent link="RElb"/>
    <child link="r_wrist"/>
  </joint>
  <link name="r_wrist"/>
  <joint name="gaze_joint" type="fixed">
    <origin xyz="-0.014976504 0 0.25770847" rpy="0 0 0"/>
    <parent link="DWYTorso"/>
    <child link="gaze"/>
  </joint>
  <link name="gaze"/>
  <joint name="torso_joint" type="fixed">
    <origin xyz="-0.014976504 0 0.15770847" rpy="0 0 0"/>
    <parent link="DWYTorso"/>
    <child link="torso"/>
  </joint>
  <link name="torso"/>
  <joint name="base_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="Waist"/>
  </joint>
  <link name="Waist"/>
  <joint name="imu_joint" type="fixed">
    <origin xyz="-0.072 -0.0068 0.044" rpy="1.57079632679 0 1.57079632679"/>
    <parent link="world"/>
    <child link="imu_link"/>
  </joint>
  <link name="imu_link"/>
  <joint name="l_ankle_joint" type="fixed">
    <origin xyz="0 0.0726 -0.4268" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="l_ankle"/>
  </joint>
  <link name="l_ankle"/>
  <joint name="l_foot_lower_left_joint" type="fixed">
    <origin xyz="-0.07 0.1226 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="l_foot_lower_left_link"/>
  </joint>
  <link name="l_foot_lower_left_link"/>
  <joint name="l_foot_lower_right_joint" type="fixed">
    <origin xyz="-0.07 0.0226 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="l_foot_lower_right_link"/>
  </joint>
  <link name="l_foot_lower_right_link"/>
  <joint name="l_foot_upper_left_joint" type="fixed">
    <origin xyz="0.13 0.1226 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="l_foot_upper_left_link"/>
  </joint>
  <link name="l_foot_upper_left_link"/>
  <joint name="l_foot_upper_right_joint" type="fixed">
    <origin xyz="0.13 0.0226 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="l_foot_upper_right_link"/>
  </joint>
  <link name="l_foot_upper_right_link"/>
  <joint name="l_leg_ft_joint" type="fixed">
    <origin xyz="0 0.0726 -0.4918" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="l_leg_ft"/>
  </joint>
  <link name="l_leg_ft"/>
  <joint name="l_sole_joint" type="fixed">
    <origin xyz="0 0.0726 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="l_sole"/>
  </joint>
  <link name="l_sole"/>
  <joint name="l_toe_joint" type="fixed">
    <origin xyz="0.13 0.0726 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="l_toe"/>
  </joint>
  <link name="l_toe"/>
  <joint name="r_ankle_joint" type="fixed">
    <origin xyz="0 -0.0726 -0.4268" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="r_ankle"/>
  </joint>
  <link name="r_ankle"/>
  <joint name="r_foot_lower_left_joint" type="fixed">
    <origin xyz="-0.07 -0.0226 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="r_foot_lower_left_link"/>
  </joint>
  <link name="r_foot_lower_left_link"/>
  <joint name="r_foot_lower_right_joint" type="fixed">
    <origin xyz="-0.07 -0.1226 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="r_foot_lower_right_link"/>
  </joint>
  <link name="r_foot_lower_right_link"/>
  <joint name="r_foot_upper_left_joint" type="fixed">
    <origin xyz="0.13 -0.0226 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="r_foot_upper_left_link"/>
  </joint>
  <link name="r_foot_upper_left_link"/>
  <joint name="r_foot_upper_right_joint" type="fixed">
    <origin xyz="0.13 -0.1226 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="r_foot_upper_right_link"/>
  </joint>
  <link name="r_foot_upper_right_link"/>
  <joint name="r_leg_ft_joint" type="fixed">
    <origin xyz="0 -0.0726 -0.4918" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="r_leg_ft"/>
  </joint>
  <link name="r_leg_ft"/>
  <joint name="r_sole_joint" type="fixed">
    <origin xyz="0 -0.0726 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="r_sole"/>
  </joint>
  <link name="r_sole"/>
  <joint name="r_toe_joint" type="fixed">
    <origin xyz="0.13 -0.0726 -0.5168" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="r_toe"/>
  </joint>
  <link name="r_toe"/>
  <joint name="reference" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="world"/>
    <child link="base_link"/>
  </joint>
  <link name="base_link"/>
</robot>
