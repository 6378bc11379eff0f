"""cvp_rs: give a static character mesh the skeleton, weights, UVs and animation of a rigged one.

Implements Chang, Chen, Luo & Huang, *Skeleton-driven Animation Transfer based on Consistent
Volume Parameterization*, with a Rust core. Loading and surface preparation::

    import cvp_rs
    rig = cvp_rs.load_rig("CesiumMan.glb")
    mesh = cvp_rs.load_mesh("SMPL_human_man.obj")
    pairs = cvp_rs.load_features("CesiumMan__SMPL_human_man.json", rig, mesh)
    rig.surface().summary()
"""

from ._core import __version__
from .batch import BatchResult, batch
from .complete import complete_features, save_features
from .cross import CrossMap, SurfaceMap, cross_parameterize
from .crowd import CrowdResult, crowd
from .errors import ArgumentError, CvpError, FeatureError, FileFormatError, InternalError, MeshError
from .features import FeaturePairs, load_features, parse_features
from .mvc import MvcCage, VolumeMapResult, mvc_interpolate, mvc_weights, volume_map
from .register import Registration, register
from .results import CrossStats, PatchMismatch, PatchNormalMismatch, SurfaceSummary, TransferReport
from .rig import Channel, Clip, Mesh, Part, Rig, load_mesh, load_rig
from .suggest import suggest_features
from .surface import DEFAULT_WELD_TOLERANCE, Component, Surface
from .transfer import Transfer, transfer

__all__ = [
    "BatchResult",
    "CrowdResult",
    "batch",
    "crowd",
    "CrossMap",
    "CrossStats",
    "PatchMismatch",
    "PatchNormalMismatch",
    "SurfaceSummary",
    "TransferReport",
    "SurfaceMap",
    "Transfer",
    "transfer",
    "cross_parameterize",
    "complete_features",
    "save_features",
    "suggest_features",
    "DEFAULT_WELD_TOLERANCE",
    "ArgumentError",
    "Channel",
    "Clip",
    "Component",
    "CvpError",
    "FeatureError",
    "FeaturePairs",
    "FileFormatError",
    "InternalError",
    "Mesh",
    "MeshError",
    "Part",
    "Registration",
    "Rig",
    "Surface",
    "VolumeMapResult",
    "__version__",
    "load_features",
    "load_mesh",
    "load_rig",
    "MvcCage",
    "mvc_interpolate",
    "mvc_weights",
    "parse_features",
    "register",
    "volume_map",
]
