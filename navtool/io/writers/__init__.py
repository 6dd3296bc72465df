"""Writing: canonical and fused MCAP (bulk chunk writer), report MCAP, calibrated logs, ROS 1
bags, re-containering."""
