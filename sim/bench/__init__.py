"""What the system is measured with: the safety suite, its metrics and baselines, and the detection-quality set."""
