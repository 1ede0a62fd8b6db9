"""The numeric inner loops, written once: plain Python over numpy arrays, compiled with numba.

Each kernel module in this package is ordinary Python (loops over arrays and scalars, no Python
objects) whose functions are decorated with `@kernel`. The same source is both the readable
reference and the fast path:

- the **compiled** backend wraps every kernel in `numba.njit(cache=True)` (no fastmath, so the
  floating-point operations are IEEE's, in the source's order), and the machine code is cached on
  disk next to the module (or under NUMBA_CACHE_DIR) for every later process;
- the **python** backend leaves the functions as they are, interpreted.

The backend is chosen once per process, at the first import of this package, from the environment:
QUADPLAN_BACKEND = auto | compiled | python (default auto: compiled when numba imports), and
QUADPLAN_PURE_PYTHON=1 (the older switch) means python. `BACKEND` holds the resolved choice; the
sweep records it in run.json, and spawned workers inherit it through the environment.

Tests compare the two on the same inputs without a second process: `interpreted(module)` loads a
second copy of a kernel module with every kernel left interpreted, calling its own interpreted
kernels, so the reference is the source itself and not a twin.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from types import ModuleType

BACKENDS = ("auto", "compiled", "python")


def _resolve() -> str:
    choice = os.environ.get("QUADPLAN_BACKEND", "auto").strip().lower() or "auto"
    if choice not in BACKENDS:
        raise ImportError(f"QUADPLAN_BACKEND={choice!r}: expected one of {', '.join(BACKENDS)}")
    if os.environ.get("QUADPLAN_PURE_PYTHON") and choice != "compiled":
        return "python"
    if choice == "python":
        return "python"
    try:
        import numba  # noqa: F401
    except ImportError:
        if choice == "compiled":
            raise ImportError("QUADPLAN_BACKEND=compiled, but numba is not installed") from None
        return "python"
    return "compiled"


BACKEND: str = _resolve()
COMPILED: bool = BACKEND == "compiled"

# While a module is loaded by `interpreted`, its kernels stay Python.
_interpreting = False


def kernel(fn=None, *, inline: bool = False):
    """Mark `fn` as a kernel: compiled with numba under the compiled backend, else left as it is.

    `@kernel(inline=True)`: a small helper that numba inlines into its callers (numba links each
    kernel it calls as a separate function, which costs a call per use in an inner loop)."""
    if fn is None:
        return lambda f: kernel(f, inline=inline)
    if _interpreting or not COMPILED:
        return fn
    import numba

    return numba.njit(cache=True, fastmath=False, nogil=True, inline="always" if inline else "never")(fn)


def interpreted(module: ModuleType) -> ModuleType:
    """A second copy of kernel `module` with every kernel interpreted (the reference, for tests)."""
    global _interpreting
    name = module.__name__ + "__interpreted"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, module.__file__)
    copy = importlib.util.module_from_spec(spec)
    _interpreting = True
    try:
        spec.loader.exec_module(copy)
    finally:
        _interpreting = False
    sys.modules[name] = copy
    return copy


KERNEL_MODULES = ("cells", "clusters", "grid", "local", "occupancy", "rays", "sense", "solids", "space", "vo3d",
                  "voxel", "voxel_dstar", "voxel_search")


def cold() -> bool:
    """Whether some kernel module has no machine code cached yet (the first run after an install, or
    after its source changed): the next process to call it compiles it first, which takes a minute or
    two. (A kernel that no run has needed yet compiles when first called, in seconds.)"""
    if not COMPILED:
        return False
    try:
        from numba.core.registry import CPUDispatcher

        for name in KERNEL_MODULES:
            module = importlib.import_module(f"{__name__}.{name}")
            dispatchers = [obj for obj in vars(module).values()
                           if isinstance(obj, CPUDispatcher) and obj.targetoptions.get("inline") != "always"]
            if dispatchers and not any(os.path.exists(d._cache._cache_file._index_path) for d in dispatchers):
                return True
    except Exception:   # numba's cache layout is its own business: assume warm rather than fail
        return False
    return False
