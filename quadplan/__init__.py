"""quadplan: a MuJoCo physics-based benchmark suite for quadrotor path planning."""

__version__ = "0.1.0"

# The package is laid out by layer (worlds, flight, planners, kernels, sweeps, outputs; cli and env on
# top). Code written against the flat layout of earlier versions (`quadplan.bench`, `quadplan.sim`, ...)
# keeps working: each old name is the module at its new place (the same module object, so patching
# either name patches both, and `python -m quadplan.report` still runs).
import importlib as _importlib
import importlib.abc as _abc
import importlib.util as _util
import sys as _sys

_MOVED = {
    "scenario": "worlds",
    "families": "worlds",
    "motion": "worlds",
    "world": "worlds",
    "optimal": "worlds",
    "model": "worlds",
    "geometry": "worlds",
    "scenarios": "worlds",
    "sim": "flight",
    "control": "flight",
    "dynamics": "flight",
    "airframe": "flight",
    "conditions": "flight",
    "sensing": "flight",
    "metrics": "flight",
    "schema": "flight",
    "segment_layout": "flight",
    "_fastctl": "flight",
    "bench": "sweeps",
    "suite": "sweeps",
    "executor": "sweeps",
    "ray_executor": "sweeps",
    "ray_watchdog": "sweeps",
    "episodelog": "sweeps",
    "plugins": "sweeps",
    "report": "outputs",
    "record": "outputs",
    "viewer": "outputs",
    "text": "common",
    "safeio": "common",
}


class _Moved(_abc.MetaPathFinder, _abc.Loader):
    @staticmethod
    def _target(name: str) -> str | None:
        head, _, tail = name.partition(".")
        if head != "quadplan" or "." in tail or tail not in _MOVED:
            return None
        return f"quadplan.{_MOVED[tail]}.{tail}"

    def find_spec(self, name, path=None, target=None):
        new = self._target(name)
        if new is None:
            return None
        real = _util.find_spec(new)
        spec = _util.spec_from_loader(name, self, is_package=real.submodule_search_locations is not None)
        return spec

    def create_module(self, spec):
        return _importlib.import_module(self._target(spec.name))

    def exec_module(self, module):
        pass

    def get_code(self, name):   # for `python -m quadplan.OLD`
        real = _util.find_spec(self._target(name))
        return real.loader.get_code(real.name)

    def is_package(self, name):
        return False


_sys.meta_path.insert(0, _Moved())   # before any other finder: an old name is always the moved module
