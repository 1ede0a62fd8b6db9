"""The sensor's noise (quadplan/flight/sensing.py): the planner's noisy view of the true state, in numbers.

One capture draws a row z of 6 + 4 n scaled normals: the ego position (3) and velocity (3), then the n
obstacles' positions (2 n) and velocities (2 n). The view is the truth plus z, element by element; the
sensor makes the observation's objects around these arrays.
"""

from __future__ import annotations

from quadplan.kernels import kernel


@kernel
def noisy_states(z, position, velocity, static_positions, static_velocities, positions, velocities, ego,
                 obstacle_positions, obstacle_velocities):
    """ego[0] = position + z[0:3], ego[1] = velocity + z[3:6]; obstacle i's position and velocity plus its
    noise into row i of obstacle_positions and obstacle_velocities (n, 2). The first k obstacles' true states
    are static_positions / static_velocities (k, 2), the others' positions / velocities (n - k, 2)."""
    for j in range(3):
        ego[0, j] = position[j] + z[j]
        ego[1, j] = velocity[j] + z[3 + j]
    n, k = obstacle_positions.shape[0], static_positions.shape[0]
    for i in range(n):
        for j in range(2):
            p = static_positions[i, j] if i < k else positions[i - k, j]
            v = static_velocities[i, j] if i < k else velocities[i - k, j]
            obstacle_positions[i, j] = p + z[6 + 2 * i + j]
            obstacle_velocities[i, j] = v + z[6 + 2 * n + 2 * i + j]
