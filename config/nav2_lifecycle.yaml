# DeepSpatial under Nav2's lifecycle manager: a lifecycle_manager of its own for the two managed nodes
# (`deepspatial run --managed`), beside Nav2's. README: "Putting it into a Nav2 robot", "Lifecycle (managed) mode".
#
#   ros2 run nav2_lifecycle_manager lifecycle_manager --ros-args -r __node:=lifecycle_manager_deepspatial \
#       --params-file nav2_lifecycle.yaml        (or a Node in the robot's launch file with this file)
#
# bond_timeout 0.0: the nodes are rclpy nodes and the bond package (bond/msg/Status heartbeats, bondcpp) is not
# on the registries this is built from, so they form no bond. With Nav2's default 4.0 s this manager would wait
# 2 s for a heartbeat after activating each node, log "unable to be reached ... by bond" and abort the bring-up.
# Without the bond a crashed node is not noticed by the manager: the supervisor's own watchdog zero and the
# base's cmd_vel timeout cover that, and systemd restarts the process (config/deepspatial.service).
lifecycle_manager_deepspatial:
  ros__parameters:
    use_sim_time: false
    autostart: true
    bond_timeout: 0.0
    attempt_respawn_reconnection: false
    # configure and activate in this order; deactivate, cleanup and shutdown in reverse (the gate goes first)
    node_names:
      - deepspatial_perception
      - deepspatial_supervisor
