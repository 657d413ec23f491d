"""The simulator: drives the system through its real inputs. world/ (the truth), sensors/ (what the robot sees of
it), runner.py (the loop) around stack.py (the real stack), bench/ (what it is measured with), demo.py."""
