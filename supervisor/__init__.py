"""Supervisor: decision state machine, cmd_vel gate, event log and the ROS edge."""
