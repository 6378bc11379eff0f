import sys
from pathlib import Path

# The benches share the data locations and tables with the tests.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
