"""Worlds: scenario files and references, generated families, obstacle motion, the MJCF world, the optimal path."""
