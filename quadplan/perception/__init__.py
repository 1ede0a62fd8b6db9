"""Perception (SPEC §8): what the quad's own sensors see, turned into what a planner observes.

One job per module: `rays` (depth-camera and LiDAR ray patterns on the body frame and their cast with
`mujoco.mj_multiRay`, with range noise, dropout and quantisation), `occupancy` (a bounded log-odds voxel
map of the static world), `tracking` (points the map does not explain, clustered and tracked by a
constant-velocity filter) and `pipeline` (the sensor, map and tracker behind one `Observation`).
"""
