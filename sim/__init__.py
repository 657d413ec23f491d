"""Simulated world and synthetic RGB-D camera; drives the system through its real inputs."""
