"""Session fixtures over the real test data, and the loud failure when it is missing."""

from __future__ import annotations

import pytest
from data_paths import DATA, SOURCE_TABLE, SOURCES, TARGET_TABLE, TARGETS


def pytest_configure(config):
    # Registered once even when tests/ and benches/ run together (both conftests ask for it).
    if not config.pluginmanager.has_plugin("data_checks"):
        config.pluginmanager.import_plugin("data_checks")


@pytest.fixture(scope="session")
def rigs():
    import cvp_rs

    return {name: cvp_rs.load_rig(SOURCES / name) for name in SOURCE_TABLE}


@pytest.fixture(scope="session")
def meshes():
    import cvp_rs

    return {name: cvp_rs.load_mesh(TARGETS / name) for name in TARGET_TABLE}


@pytest.fixture(scope="session", autouse=True)
def data_stays_untouched():
    """Tests write only to temporary folders: fail the run if anything appears in or changes under
    the test data folder (tests/data, or CVP_TEST_DATA)."""

    def listing():
        return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in DATA.rglob("*")}

    before = listing()
    yield
    after = listing()
    assert after == before, f"test data changed: {sorted(set(after) ^ set(before))}"
