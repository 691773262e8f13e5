"""Drone side: links, AprilTag detection, guidance."""
