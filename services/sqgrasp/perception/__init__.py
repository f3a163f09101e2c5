"""Perception on the robot side: where the object is, from a camera image."""
