"""The ROS 2 edge: both nodes and their message, parameter and pairing helpers (the only ROS imports)."""
