"""Build hook, nothing else: everything about the package is in pyproject.toml.

The physics segment in quadplan/flight/_fastctl.c reads MuJoCo's structs, whose headers ship inside the
mujoco wheel (a build requirement in pyproject.toml): this adds that include directory. Without
mujoco at build time the extension is compiled without its segment (the controller alone) and
quadplan flies the Python segment. The extension also includes quadplan/flight/_segment_layout.h (generated
from quadplan/flight/segment_layout.py): a dependency, so that a changed layout rebuilds it and an sdist
carries it.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext


class BuildExt(build_ext):
    def finalize_options(self):
        super().finalize_options()
        for ext in self.extensions:
            if ext.name == "quadplan.flight._fastctl":
                ext.depends.append("quadplan/flight/_segment_layout.h")

    def build_extension(self, ext):
        if ext.name == "quadplan.flight._fastctl":
            try:
                import mujoco

                ext.include_dirs.append(str(Path(mujoco.__file__).resolve().parent / "include"))
            except ImportError:
                ext.define_macros.append(("QUADPLAN_NO_MUJOCO_HEADERS", "1"))
        super().build_extension(ext)


setup(cmdclass={"build_ext": BuildExt})
