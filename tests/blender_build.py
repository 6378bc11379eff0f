"""blender/build.py as a module of its own name (``build`` is also a PyPI package's name)."""

from __future__ import annotations

import importlib.util

from data_paths import ROOT

_spec = importlib.util.spec_from_file_location("cvp_rs_blender_build", ROOT / "blender" / "build.py")
assert _spec is not None and _spec.loader is not None
build = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(build)
