"""Scripts that print the README's figures; run from the repository root as ``python -m benchmarks.<name>``."""
