"""Decision policies: tracks + forecasts + robot state -> Decision. Pure, no ROS."""
