"""The topic names omnistair reads and writes by default (stdlib only).

A recording (a ROS 2 bag: ``record``, ``replay``, ``convert``) and the wire (DDS: ``deploy run``,
``deploy bridge``) share the ROS 2 names of the Mid-360 clouds and the odometry; on DDS a ROS 2 topic
``/name`` is ``rt/name`` (:func:`omnistair.dds.ros2_msgs.ros_topic`). The G1's low-level topics have
DDS names only (Unitree's SDK publishes them without ROS 2).
"""

CLOUD_TOPIC = "/livox/lidar"
"""livox_ros_driver2's clouds (PointCloud2 with ``xfer_format`` 0, Livox CustomMsg with 1)."""
ODOM_TOPIC = "/dlio/odom_node/odom"
"""DLIO's odometry of the pelvis (nav_msgs/Odometry)."""
GROUND_TRUTH_ODOM_TOPIC = "/omnistair/ground_truth/odom"
"""The true pelvis pose of a simulated recording (nav_msgs/Odometry, frame 'world')."""
LOWSTATE_TOPIC = "rt/lowstate"
"""The G1's state (DDS topic, ``unitree_hg::msg::dds_::LowState_``)."""
LOWCMD_TOPIC = "rt/lowcmd"
"""The G1's joint commands (DDS topic, ``unitree_hg::msg::dds_::LowCmd_``)."""
