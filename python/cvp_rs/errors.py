"""The exception hierarchy of cvp_rs.

Defined once, in the Rust binding (``rust/cvp-py/src/errors.rs``), and re-exported here so that
Python code raises exactly the same classes:

``CvpError`` ─ ``FileFormatError``, ``MeshError``, ``FeatureError``, ``ArgumentError``,
``InternalError``.
"""

from ._core import (
    ArgumentError,
    CvpError,
    FeatureError,
    FileFormatError,
    InternalError,
    MeshError,
)

__all__ = [
    "ArgumentError",
    "CvpError",
    "FeatureError",
    "FileFormatError",
    "InternalError",
    "MeshError",
]
