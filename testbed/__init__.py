"""What tests and benchmarks both drive the product with, never shipped (not in the wheel's packages).

The ROS process harness (``ros_harness``), the navigation/base stand-ins and the synthetic camera publisher
run as ``python -m testbed.<name>``, a fake robot on a real graph, scripted tracks and forecasts
(``decision_fakes``), a live API over real HTTP (``api_live``) and a throwaway Postgres and S3 (``pg_harness``).
The product packages never import it (tests/system/test_layering.py).
"""
