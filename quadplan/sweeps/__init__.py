"""Sweeps: planning a sweep, executors (local, Ray), the durable log, plug-ins, `quadplan bench`."""
