"""pytest plugin for tests marked ``needs_data``: both conftest.py files (tests, benches) register
it, so a run without the real test data fails the same way in both."""

from __future__ import annotations

import pytest
from data_paths import DATA, ENV, missing_message

_SHORT = f"needs the test data, not found at {DATA} (see {ENV})"


def pytest_report_header(config):
    msg = missing_message()
    return f"test data: MISSING - {msg}" if msg else f"test data: {DATA}"


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    # Before any fixture: a test that needs the data fails saying where the data was looked for,
    # not with whatever a loader raises on the first missing file. Never a skip: a run without
    # the data must not look green.
    if item.get_closest_marker("needs_data") and missing_message():
        pytest.fail(_SHORT, pytrace=False)


def pytest_terminal_summary(terminalreporter, config):
    msg = missing_message()
    n = sum(1 for r in terminalreporter.stats.get("error", []) if _SHORT in str(r.longrepr))
    if msg and n:
        terminalreporter.write_sep("!", f"{n} tests need the test data", red=True, bold=True)
        terminalreporter.write_line(msg)
