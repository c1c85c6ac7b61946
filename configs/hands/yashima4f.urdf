<?xml version="1.0"?>
<!-- Four-finger variant of the reconstructed Yashima (2004) hand (configs/hands/yashima3f.urdf;
     jaxmanip docs/design.md, "The system"): not the paper's hand, a second hand for planning with other
     hands (issue 10). Same link geometry, masses, limits and plates as yashima3f; only the
     number of fingers and their spacing differ.
     Palm frame {U}: z up, the common base point of the four first joints at the origin.
     Each finger: joint 1 about z (finger azimuth 0/90/180/270 deg), link 1 horizontal and radial
     (0.14 m), joints 2 and 3 about -y of the finger plane (positive angles lift the finger),
     link 2 0.2 m, link 3 a flat plate 0.2 m x 0.07 m whose collision box +z face (the contact
     face) contains the link axis. Links are uniform boxes of 0.5 kg. Limits: joint 1 +-60 deg,
     joint 2 [45, 135] deg, joint 3 [-150, -10] deg; effort 1 N m (joint 1), 2 N m (joints 2, 3).
     Adjacent fingers are 90 deg apart: the planner's finger-finger clearance check
     (contact.clearance) keeps neighbouring plates apart when their joint 1s turn toward each
     other. The paper gives no limits; these are ours. -->
<robot name="yashima4f">
  <link name="palm"/>
  <link name="f1_link1">
    <inertial>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="3.33333333e-05" ixy="0" ixz="0" iyy="0.000833333333" iyz="0" izz="0.000833333333"/>
    </inertial>
    <visual>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <geometry><box size="0.14 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="f1_link2">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="3.33333333e-05" ixy="0" ixz="0" iyy="0.00168333333" iyz="0" izz="0.00168333333"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="f1_link3">
    <inertial>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000208333333" ixy="0" ixz="0" iyy="0.00167083333" iyz="0" izz="0.00187083333"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="0.2 0.07 0.01"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="0.2 0.07 0.01"/></geometry>
    </collision>
  </link>
  <joint name="f1_joint1" type="revolute">
    <parent link="palm"/>
    <child link="f1_link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.04719755" upper="1.04719755" effort="1.0" velocity="10"/>
  </joint>
  <joint name="f1_joint2" type="revolute">
    <parent link="f1_link1"/>
    <child link="f1_link2"/>
    <origin xyz="0.14 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.785398163" upper="2.35619449" effort="2.0" velocity="10"/>
  </joint>
  <joint name="f1_joint3" type="revolute">
    <parent link="f1_link2"/>
    <child link="f1_link3"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.61799388" upper="-0.174532925" effort="2.0" velocity="10"/>
  </joint>
  <link name="f2_link1">
    <inertial>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="3.33333333e-05" ixy="0" ixz="0" iyy="0.000833333333" iyz="0" izz="0.000833333333"/>
    </inertial>
    <visual>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <geometry><box size="0.14 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="f2_link2">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="3.33333333e-05" ixy="0" ixz="0" iyy="0.00168333333" iyz="0" izz="0.00168333333"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="f2_link3">
    <inertial>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000208333333" ixy="0" ixz="0" iyy="0.00167083333" iyz="0" izz="0.00187083333"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="0.2 0.07 0.01"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="0.2 0.07 0.01"/></geometry>
    </collision>
  </link>
  <joint name="f2_joint1" type="revolute">
    <parent link="palm"/>
    <child link="f2_link1"/>
    <origin xyz="0 0 0" rpy="0 0 1.57079633"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.04719755" upper="1.04719755" effort="1.0" velocity="10"/>
  </joint>
  <joint name="f2_joint2" type="revolute">
    <parent link="f2_link1"/>
    <child link="f2_link2"/>
    <origin xyz="0.14 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.785398163" upper="2.35619449" effort="2.0" velocity="10"/>
  </joint>
  <joint name="f2_joint3" type="revolute">
    <parent link="f2_link2"/>
    <child link="f2_link3"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.61799388" upper="-0.174532925" effort="2.0" velocity="10"/>
  </joint>
  <link name="f3_link1">
    <inertial>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="3.33333333e-05" ixy="0" ixz="0" iyy="0.000833333333" iyz="0" izz="0.000833333333"/>
    </inertial>
    <visual>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <geometry><box size="0.14 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="f3_link2">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="3.33333333e-05" ixy="0" ixz="0" iyy="0.00168333333" iyz="0" izz="0.00168333333"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="f3_link3">
    <inertial>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000208333333" ixy="0" ixz="0" iyy="0.00167083333" iyz="0" izz="0.00187083333"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="0.2 0.07 0.01"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="0.2 0.07 0.01"/></geometry>
    </collision>
  </link>
  <joint name="f3_joint1" type="revolute">
    <parent link="palm"/>
    <child link="f3_link1"/>
    <origin xyz="0 0 0" rpy="0 0 3.14159265"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.04719755" upper="1.04719755" effort="1.0" velocity="10"/>
  </joint>
  <joint name="f3_joint2" type="revolute">
    <parent link="f3_link1"/>
    <child link="f3_link2"/>
    <origin xyz="0.14 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.785398163" upper="2.35619449" effort="2.0" velocity="10"/>
  </joint>
  <joint name="f3_joint3" type="revolute">
    <parent link="f3_link2"/>
    <child link="f3_link3"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.61799388" upper="-0.174532925" effort="2.0" velocity="10"/>
  </joint>
  <link name="f4_link1">
    <inertial>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="3.33333333e-05" ixy="0" ixz="0" iyy="0.000833333333" iyz="0" izz="0.000833333333"/>
    </inertial>
    <visual>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <geometry><box size="0.14 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="f4_link2">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="3.33333333e-05" ixy="0" ixz="0" iyy="0.00168333333" iyz="0" izz="0.00168333333"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.02 0.02"/></geometry>
    </visual>
  </link>
  <link name="f4_link3">
    <inertial>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000208333333" ixy="0" ixz="0" iyy="0.00167083333" iyz="0" izz="0.00187083333"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="0.2 0.07 0.01"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.1 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="0.2 0.07 0.01"/></geometry>
    </collision>
  </link>
  <joint name="f4_joint1" type="revolute">
    <parent link="palm"/>
    <child link="f4_link1"/>
    <origin xyz="0 0 0" rpy="0 0 4.71238898"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.04719755" upper="1.04719755" effort="1.0" velocity="10"/>
  </joint>
  <joint name="f4_joint2" type="revolute">
    <parent link="f4_link1"/>
    <child link="f4_link2"/>
    <origin xyz="0.14 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.785398163" upper="2.35619449" effort="2.0" velocity="10"/>
  </joint>
  <joint name="f4_joint3" type="revolute">
    <parent link="f4_link2"/>
    <child link="f4_link3"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.61799388" upper="-0.174532925" effort="2.0" velocity="10"/>
  </joint>
</robot>
