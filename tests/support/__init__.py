"""Helpers only the tests use (ONNX model fixtures, child processes under ``procs/``); shared ones are in testbed/."""
