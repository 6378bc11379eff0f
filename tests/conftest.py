"""Session fixtures over the real shared data."""

from __future__ import annotations

import pytest
from shared_data import DATA, SOURCE_TABLE, SOURCES, TARGET_TABLE, TARGETS


@pytest.fixture(scope="session")
def rigs():
    import cvp_rs

    return {name: cvp_rs.load_rig(SOURCES / name) for name in SOURCE_TABLE}


@pytest.fixture(scope="session")
def meshes():
    import cvp_rs

    return {name: cvp_rs.load_mesh(TARGETS / name) for name in TARGET_TABLE}


@pytest.fixture(scope="session", autouse=True)
def shared_data_stays_untouched():
    """Tests write only to temporary folders: fail the run if anything appears in or changes under shared/."""

    def listing():
        return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in DATA.rglob("*")}

    before = listing()
    yield
    after = listing()
    assert after == before, f"shared data changed: {sorted(set(after) ^ set(before))}"
