"""quadplan: a MuJoCo physics-based benchmark suite for quadrotor path planning."""

__version__ = "0.1.0"
