"""Planner plug-ins that are not installed: `--plugin MODULE_OR_FILE.py`.

A plug-in is an importable module name or a path to a `.py` file; importing it registers one or more
`Planner` subclasses (`@quadplan.planners.register`). Installed plug-ins need none of this: their
entry points (group `quadplan.planners`) are loaded with the built-ins (see `quadplan.planners`).

`check_plugins` imports them in this process before anything runs and refuses, with one line, a plug-in
that does not import, registers no planner, takes a built-in's name, or whose planner cannot be
constructed with its defaults. Every worker process then calls `load_plugins` with the same list. A file
is imported under a module name derived from its absolute path, so two files with the same name do not
clash and a worker imports exactly the file the parent checked. `fingerprint` records each plug-in with
the sha256 of its source, so that a resumed sweep can refuse different plug-in code.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from quadplan.common import safeio
from quadplan.planners import REGISTRY, Planner, planner_names

MAX_PLUGIN_BYTES = 4 * 2**20   # bytes of a plug-in source file


class PluginError(ValueError):
    """A plug-in that cannot be used; `str(e)` is one line naming it."""


def is_file(ref: str) -> bool:
    return ref.endswith(".py") or "/" in ref or "\\" in ref


def _module_name(path: Path) -> str:
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    stem = "".join(c if c.isalnum() else "_" for c in path.stem)
    return f"quadplan_plugin_{stem}_{digest}"


def _import(ref: str):
    if not is_file(ref):
        return importlib.import_module(ref)
    path = Path(ref).expanduser().resolve()
    if not path.exists():
        raise FileNotFoundError(f"no such file: {ref}")
    if path.suffix != ".py":
        raise PluginError(f"--plugin {ref}: not a .py file (give a Python source file or a module name)")
    if not safeio.is_regular(path):
        raise PluginError(f"--plugin {ref}: not a regular file")
    if path.stat().st_size > MAX_PLUGIN_BYTES:
        raise PluginError(f"--plugin {ref}: larger than {MAX_PLUGIN_BYTES} bytes")
    name = _module_name(path)
    if name in sys.modules:
        return sys.modules[name]
    # Its folder goes on the import path (last, so that it shadows nothing): a plug-in file can import
    # the modules beside it, in this process and in every worker, which import it the same way.
    if str(path.parent) not in sys.path:
        sys.path.append(str(path.parent))
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module          # before exec: dataclasses and pickling look the module up
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


def load_plugins(refs) -> list[str]:
    """Import each plug-in (idempotent); the names of the planners they registered, in order."""
    planner_names()                     # built-ins and entry points first: a clash is then the plug-in's
    names: list[str] = []
    for ref in refs:
        before = set(REGISTRY)
        try:
            module = _import(ref)
        except SystemExit as e:
            raise PluginError(f"--plugin {ref}: exits on import (SystemExit: {e.code})") from None
        except PluginError:
            raise
        except Exception as e:
            if isinstance(e, ValueError) and "is taken by" in str(e):   # from register()
                raise PluginError(f"--plugin {ref}: {e}") from None
            raise PluginError(f"--plugin {ref}: does not import: {_first_line(e)}") from None
        # New names, and the module's own if it was imported before (a second call, or by the caller).
        names += [n for n, c in REGISTRY.items()
                  if (n not in before or c.__module__ == module.__name__) and n not in names]
    return names


def check_plugins(refs) -> list[str]:
    """`load_plugins` and construct every planner they add; PluginError for any problem."""
    names: list[str] = []
    for ref in refs:
        found = load_plugins([ref])
        if not found:
            raise PluginError(f"--plugin {ref}: registers no planner (decorate a quadplan.planners.Planner "
                              "subclass with @quadplan.planners.register)")
        for name in found:
            cls = REGISTRY[name]
            try:
                planner = cls()
                if not isinstance(planner, Planner):
                    raise TypeError("not a Planner")
            except Exception as e:
                raise PluginError(f"--plugin {ref}: planner {name!r} cannot be constructed with its defaults: "
                                  f"{_first_line(e)}") from None
        names += found
    return names


def plugins_for(labels) -> list[str]:
    """The plug-ins a worker must import to know these planners: the module (or, for a script or a
    --plugin file, the file) of every planner that is not built in. Lets the Python API run planners
    registered in the caller's own code, `__main__` included (imported by path, so its
    `if __name__ == "__main__":` block does not run again)."""
    from quadplan.planners import BUILTINS, planner_class, split_spec

    refs: list[str] = []
    for label in labels:
        name = split_spec(label)[0]
        if name in BUILTINS:
            continue
        module = sys.modules.get(planner_class(name).__module__)
        if module is None:
            continue
        if module.__name__ == "__main__" or module.__name__.startswith("quadplan_plugin_"):
            ref = getattr(module, "__file__", None)
        else:
            ref = module.__name__
        if ref and ref not in refs:
            refs.append(ref)
    return refs


def same_plugin(a: str, b: str) -> bool:
    if is_file(a) and is_file(b):
        return Path(a).expanduser().resolve() == Path(b).expanduser().resolve()
    return a == b


def fingerprint(refs) -> list[dict]:
    """Each plug-in as {"plugin": ref as given, "path": source file, "sha256": of its source}."""
    out = []
    for ref in refs:
        if is_file(ref):
            path = Path(ref).expanduser().resolve()
        else:
            module = importlib.import_module(ref)
            path = Path(getattr(module, "__file__", "") or "")
        digest = hashlib.sha256(safeio.read_bounded(path, MAX_PLUGIN_BYTES, "plug-in")).hexdigest() \
            if safeio.is_regular(path) else None
        out.append({"plugin": ref, "path": str(path) if path.is_file() else None, "sha256": digest})
    return out
