"""Read and write ROS 1 bags and MCAP; inspect, convert, and replay recordings through the control process."""
