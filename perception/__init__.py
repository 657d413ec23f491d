"""Perception core: frames -> tokens -> tracks -> predictions. Pure Python + numpy, no ROS."""
