"""Where the real test data lives, and the tables of shared/data/README.md (tests and benches)."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    env = os.environ.get("CVP_SHARED_DIR")
    d = Path(env) if env else ROOT.parent / "shared"
    if not (d / "data").is_dir():
        raise RuntimeError(
            f"shared test data not found at {d}; put the project's shared/ folder beside the checkout "
            "or set CVP_SHARED_DIR"
        )
    return d


DATA = shared_dir() / "data"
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
PAIRS = sorted(p.name for p in FEATURES.glob("*.json"))


def pair_files(name: str) -> tuple[Path, Path, Path]:
    src, tgt = name[: -len(".json")].split("__")
    s = next(SOURCES.glob(src + ".*"))
    t = next(TARGETS.glob(tgt + ".*"))
    return s, t, FEATURES / name
