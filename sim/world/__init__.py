"""The simulated world: the robot, its route and odometry, the actors and the named scenarios."""
