# grid_map_msgs/msg/GridMapInfo, ROS 2: resolution [m/cell], lengths [m], pose of the map centre.
float64 resolution
float64 length_x
float64 length_y
geometry_msgs/Pose pose
