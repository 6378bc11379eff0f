import sys
from pathlib import Path

# The benches share the data locations and tables with the tests.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def pytest_configure(config):
    # Registered once even when tests/ and benches/ run together (both conftests ask for it).
    if not config.pluginmanager.has_plugin("data_checks"):
        config.pluginmanager.import_plugin("data_checks")
