"""Coverage-guided fuzz (atheris, libFuzzer's engine) of the feature reader users go through:
``cvp_rs.load_features`` on a ``cvp-features/1`` file (UTF-8 decoding, JSON, the façade's checks
in ``features.py``, then the core's snapping ``cvp_core::io::features``), against two small fixed
meshes. Every input must load or raise a ``CvpError`` other than ``InternalError`` (a caught Rust
panic); any other exception is a crash.

    pip install atheris
    python tests/fuzz/fuzz_features.py CORPUS_DIR [libFuzzer flags, e.g. -runs=1000000]

benches/README.md ("Fuzzing") has the campaign's command and figures; tests/test_fuzz.py replays
tests/fuzz/{corpus,regressions}/features/ through :func:`check` in the regular suite.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

# An octahedron (6 vertices, closed): enough room for 4+ distinct pairs, and indices/positions
# that are off the surface, out of range or duplicated are all reachable.
OCTA_V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
OCTA_F = np.array(
    [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], dtype=np.int64
)


def meshes() -> tuple[object, object]:
    """The source and target meshes (the target scaled and shifted, so that positions differ)."""
    from cvp_rs.rig import Mesh

    def mesh(name: str, v: np.ndarray) -> Mesh:
        return Mesh(
            path=name, positions=v, faces=OCTA_F, vertex_part=np.zeros(6, dtype=np.int64), part_names=[name]
        )

    return mesh("source", OCTA_V), mesh("target", OCTA_V * 2 + 1)


class Checker:
    """Writes each input to one scratch file and loads it as a user would."""

    def __init__(self) -> None:
        import cvp_rs

        self.cvp_rs = cvp_rs
        self.source, self.target = meshes()
        self.dir = tempfile.mkdtemp(
            prefix="cvp-fuzz-features-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None
        )
        self.path = Path(self.dir) / "features.json"

    def __call__(self, data: bytes) -> bool:
        """True when the input loads, False for a CvpError; raises on anything else."""
        self.path.write_bytes(data)
        try:
            pairs = self.cvp_rs.load_features(self.path, self.source, self.target)
        except self.cvp_rs.InternalError:
            raise
        except self.cvp_rs.CvpError as e:
            if not str(e).startswith(str(self.path)):
                raise AssertionError(f"the error does not name the file: {e}") from None
            return False
        assert len(pairs) >= 4 and len(pairs.source_vertex) == len(pairs.names)
        return True


def main() -> None:
    import atheris

    with atheris.instrument_imports(include=["cvp_rs"]):
        import cvp_rs.features  # noqa: F401

    check = Checker()
    atheris.Setup(sys.argv, check)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
