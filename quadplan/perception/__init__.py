"""Perception: what the quad senses of the world from ray casts (depth camera, LiDAR), the map and tracks."""
