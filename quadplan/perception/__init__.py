"""Perception: what the quad senses of its world (ray-cast scans, an occupancy map, tracks of movers)."""
