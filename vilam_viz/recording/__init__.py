"""Reading and writing robot recordings (ROS 1 bags, rosbag2 sqlite3/mcap, bare MCAP)."""
