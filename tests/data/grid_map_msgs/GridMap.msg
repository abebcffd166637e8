# grid_map_msgs/msg/GridMap, ROS 2 (grid_map's humble / rolling branches): the test suite's own copy,
# kept apart from omnistair/io/grid_map.py so that a mistake in either shows.
std_msgs/Header header
grid_map_msgs/GridMapInfo info
string[] layers
string[] basic_layers
std_msgs/Float32MultiArray[] data
uint16 outer_start_index
uint16 inner_start_index
