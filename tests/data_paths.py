"""Where the real test models live, and the tables of their README (tests and benches).

The models are in the repository (``tests/data``); ``CVP_TEST_DATA`` points at another folder with
the same ``sources/``, ``targets/`` and ``features/``. Nothing here reads a file at import, so that
without the data pytest still collects and runs every test that needs none; tests that do carry
the ``needs_data`` mark and fail with one message (``data_checks.py``).
"""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = "CVP_TEST_DATA"
DEFAULT = ROOT / "tests" / "data"

DATA = Path(os.environ[ENV]) if os.environ.get(ENV) else DEFAULT
SOURCES = DATA / "sources"
TARGETS = DATA / "targets"
FEATURES = DATA / "features"

# file: (raw vertices, welded, faces, parts = components after welding, joints, clips)
SOURCE_TABLE = {
    "CesiumMan.glb": (3273, 2338, 4672, 1, 19, 1),
    "Fox.glb": (1728, 290, 576, 1, 24, 3),
    "Quaternius_KnightCharacter.glb": (2058, 480, 956, 1, 31, 12),
    "Quaternius_Husky.glb": (3900, 962, 1920, 1, 49, 12),
    "GDQuest_mannequiny-0.3.0.glb": (10366, 7136, 13932, 59, 45, 10),
    "RobotExpressive.glb": (7214, 1820, 3237, 63, 43, 14),
}
TARGET_TABLE = {
    "SMPL_human_man.obj": 6890,
    "koala_low_resolution.obj": 3560,
    "cat-low-resolution.obj": 7949,
    "spot_low_resolution.obj": 829,
    "Quaternius_Husky_static.obj": 962,
}
# file: feature pairs. A table, not a listing of features/: with the folder missing a listing
# would be empty and every test parametrized over it would vanish instead of failing.
FEATURE_TABLE = {
    "CesiumMan__SMPL_human_man.json": 22,
    "Fox__Quaternius_Husky_static.json": 14,
    "Quaternius_Husky__koala_low_resolution.json": 14,
    "Quaternius_KnightCharacter__SMPL_human_man.json": 21,
}
PAIRS = sorted(FEATURE_TABLE)


def missing_message() -> str | None:
    """Why the data cannot be used, or None when it can."""
    lacking = [d.name for d in (SOURCES, TARGETS, FEATURES) if not d.is_dir()]
    if not lacking:
        return None
    where = f"{ENV}={os.environ[ENV]}" if os.environ.get(ENV) else f"the default ({ENV} unset)"
    return (
        f"test data not found: {DATA} lacks {', '.join(s + '/' for s in lacking)} ({where}). "
        f"The models are in the repository at tests/data; set {ENV} to a folder holding "
        "sources/, targets/ and features/, or unset it."
    )


def require_data() -> None:
    """For scripts (benches, tools): stop with the message when the data is missing."""
    msg = missing_message()
    if msg:
        raise SystemExit(msg)


def pair_files(name: str) -> tuple[Path, Path, Path]:
    src, tgt = name[: -len(".json")].split("__")
    s = next(SOURCES.glob(src + ".*"))
    t = next(TARGETS.glob(tgt + ".*"))
    return s, t, FEATURES / name


def bpy_python() -> str | None:
    """The Python with Blender's bpy the Blender tests run: CVP_BPY_PYTHON, else the clone's
    .venv-bpy (which .ci/run creates); None when neither exists."""
    for cand in (os.environ.get("CVP_BPY_PYTHON"), str(ROOT / ".venv-bpy" / "bin" / "python")):
        if cand and Path(cand).exists():
            return cand
    return None
