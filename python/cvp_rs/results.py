"""The shapes of the plain-dict results users read by key: ``Transfer.report``, ``CrossMap.stats``,
``Surface.summary()``, ``CrossMap.patch_area_mismatch()`` and ``info.describe()``.

They are ``TypedDict`` classes: a type checker knows every key and its type, while at run time the
results stay ordinary dicts (JSON dumps and ``d["key"]`` keep working). ``tests/test_typing.py``
checks that the keys here are exactly the keys the code produces.

Pairs of values are ``[source, target]``.
"""

# No `from __future__ import annotations` here, unlike the rest of the package: these annotations
# are read at run time (tests/test_typing.py walks the nested classes through `__annotations__`),
# so they must be real objects on Python 3.9 too, hence `Optional` and `Union` rather than `X | None`.
from typing import Literal, Optional, TypedDict, Union

#: Joints per output vertex: one or two JOINTS_n/WEIGHTS_n sets.
MaxInfluences = Literal[4, 8]


class SurfaceSummary(TypedDict):
    """:meth:`Surface.summary`: the facts a user checks before a transfer."""

    vertices_raw: int
    vertices_welded: int
    faces: int
    degenerate_faces: int
    duplicate_faces: int
    components: int
    boundary_loops: int
    non_manifold_edges: int
    non_manifold_vertices: int
    misoriented_edges: int
    main_component: int
    main_vertices: int
    main_faces: int
    main_closed: bool
    main_boundary_loops: int
    #: None when the main surface is not an orientable manifold.
    main_genus: Optional[int]


class ClipInfo(TypedDict):
    name: str
    duration: float
    channels: int


class EnvelopeSummary(TypedDict):
    """How an envelope around a pieced character fits it (``report["envelope"]``, ``cvp-rs
    info``); distances × the character's bbox diagonal."""

    reason: str
    vertices: int
    faces: int
    voxel_size: float
    #: Envelope vertex → nearest part: largest and mean.
    max_distance_to_parts: float
    mean_distance_to_parts: float
    #: Part vertex → envelope: largest.
    max_distance_from_parts: float
    #: Solid voxels left out of the ball (handles cut, pieces too far from the rest).
    voxels_left_out: int
    #: The closing radius used (voxels): gaps up to about twice it are bridged.
    closing_voxels: float


class ProxySummary(TypedDict):
    """How the decimated proxy a large character is mapped through stands for it
    (``report["proxy"]``); distances × the character's bbox diagonal."""

    vertices: int
    faces: int
    #: Vertices of the character's main surface.
    main_vertices: int
    #: Main-surface vertex → proxy: largest and mean.
    max_distance: float
    mean_distance: float
    #: Decimation time.
    seconds: float


class _FileFacts(SurfaceSummary):
    file: str
    bbox_diagonal: float
    #: glTF primitives (rig or mesh), 1 for other formats.
    parts: int
    #: The envelope a transfer maps this character through (it is made of pieces), else None.
    envelope: Optional[EnvelopeSummary]


class MeshInfo(_FileFacts):
    """:func:`cvp_rs.info.describe` of a static mesh."""

    kind: Literal["mesh"]


class RigInfo(_FileFacts):
    """:func:`cvp_rs.info.describe` of a rigged glTF."""

    kind: Literal["rig"]
    parts_skinned: int
    parts_rigid: int
    joints: int
    joint_roots: list[str]
    influences_per_vertex: int
    uv_sets: int
    clips: list[ClipInfo]


#: What ``cvp-rs info --json`` prints per file; ``kind`` tells the two apart.
FileInfo = Union[MeshInfo, RigInfo]


class MigrationSmoothing(TypedDict):
    """Smoothing with vertex migration on one mesh (all 0 when it is off, the default)."""

    iterations: int
    migrated: int
    last_max_move: float
    flipped_before: int
    flipped_after: int
    #: The smoothing flipped triangles and was undone.
    reverted: bool


class _TargetToSourceRounds(TypedDict):
    rounds: int


class TargetToSourceReprojection(_TargetToSourceRounds, total=False):
    """How far the reprojection moved the target → source images; only ``rounds`` (0) when off."""

    lowpass_steps: int
    radius: float
    moved_mean: float
    moved_max: float
    last_round_move_max: float


class _SourceToTargetInverted(TypedDict):
    inverted: int


class SourceToTargetReprojection(_SourceToTargetInverted, total=False):
    """The source → target map recomputed as the inverse of the reprojected one; only
    ``inverted`` (0) when the reprojection is off."""

    kept: int
    moved_mean: float
    moved_max: float


class Reprojection(TypedDict):
    target_to_source: TargetToSourceReprojection
    source_to_target: SourceToTargetReprojection


class Distortion(TypedDict):
    """log2 area ratios, parameter vs. surface, on one mesh."""

    area_log2_median: float
    area_log2_p95: float
    area_log2_max: float


# Stage names with spaces: only the functional form can spell them.
_CrossTimesAlways = TypedDict(
    "_CrossTimesAlways",
    {"prepare": float, "path network": float, "patch maps": float, "smoothing": float, "surface map": float},
)


class CrossTimes(_CrossTimesAlways, total=False):
    """Seconds per stage of :func:`cross_parameterize`; ``reprojection`` only when it ran."""

    reprojection: float


class CrossStats(TypedDict):
    """``CrossMap.stats`` (see :class:`CrossMap` for what each entry counts)."""

    paths_traced: int
    tree_paths: int
    split_paths: int
    candidates_evaluated: int
    rejected_already_joined: int
    rejected_same_feature: int
    rejected_no_consistent_path: int
    rejected_detour: int
    local_splits: list[int]
    final_chords_split: list[int]
    subdivisions: list[int]
    working_vertices: list[int]
    steiner_vertices: list[int]
    flipped_triangles: list[int]
    degenerate_triangles: list[int]
    images_in_filled_holes: list[int]
    #: The pairs describe a mirror image (the affine fit of the features has det < 0).
    features_mirrored: bool
    migration_smoothing: list[MigrationSmoothing]
    reprojection: Reprojection
    distortion: list[Distortion]
    #: Per mesh, each base triangle's patch as a fraction of the surface area.
    patch_area_share: list[list[float]]
    times: CrossTimes


class PatchMismatch(TypedDict):
    """One entry of :meth:`CrossMap.patch_area_mismatch`."""

    #: The base triangle's three feature names.
    features: tuple[str, ...]
    source_share: float
    target_share: float
    ratio: float


class PatchNormalMismatch(TypedDict):
    """One entry of ``CrossMap.patch_normal_mismatch``: a base triangle whose patches face
    opposite ways on the two meshes."""

    features: tuple[str, ...]
    #: Angle between the two patches' facings (degrees, > 90).
    angle: float
    source_share: float
    target_share: float


class TransferTimes(TypedDict):
    """Seconds per stage of :func:`cvp_rs.transfer` (with a second pass in the source's rest
    pose, each stage's time is the sum of both passes')."""

    load: float
    #: Decimating the characters above ``proxy_above`` vertices (0 when none is).
    proxy: float
    #: Registration + completion of the feature pairs (0 with ``complete=False``).
    complete: float
    cross_parameterize: float
    transfer: float
    #: The second pass, all its stages (``refine_pose``; 0 with one pass).
    refine_pose: float


class FeatureEntry(TypedDict):
    """One pair a transfer used (``TransferReport["features"]``)."""

    name: str
    source_vertex: int
    target_vertex: int
    #: Why the completion added it; "" for a pair the user gave.
    added: str


class _PartRuleAlways(TypedDict):
    part: int
    vertices: int
    #: Bounding-box diagonal × the character's.
    size: float
    rule: str
    why: str


class PartRule(_PartRuleAlways, total=False):
    """How one target part off the mapped surface got its weights (``report["parts"]``)."""

    #: The joint a ``rigid`` part follows.
    joint: int


class RestCorrectionEntry(TypedDict):
    """One joint's rest-pose correction (``report["rest_pose"]["corrections"]``)."""

    joint: str
    #: The rotation angle taking the source's rest frame of the bone onto the target's.
    degrees: float
    #: How it was found (``cvp_core::transfer::CorrectionKind``): ``ring`` (best rotation of the
    #: vertices it drives onto their images), else ``bone`` (swing onto the mapped bone, twist
    #: from the parent), ``children`` (best rotation of the child bones), ``parent`` (the
    #: parent's; identity at a root).
    kind: str
    #: Source vertices the joint drives by more than half that were read.
    ring_vertices: int


class RestPoseSummary(TypedDict):
    """``report["rest_pose"]``: which rest pose the file shows and every joint's correction."""

    #: ``target`` (the default pose is the target as modelled) or ``source`` (the source's rest pose).
    rest: str
    #: Whether the bind mesh was re-posed into the source's rest pose (``normalize_pose``).
    normalized: bool
    #: Whether the corrections were computed (``rest_correction``); all identity otherwise.
    corrected: bool
    #: Every joint, largest correction first.
    corrections: list[RestCorrectionEntry]
    #: Joints whose large correction was not read off their own ring, one sentence each.
    notes: list[str]
    #: 1, or 2 when the target was mapped again re-posed into the source's rest pose.
    passes: int
    #: The first (with one pass: the only) pass's largest correction.
    first_pass_largest_degrees: float


class _TransferReportAlways(TypedDict):
    source: str
    target: str
    #: The feature file (or the FeaturePairs' path).
    features_file: str
    #: Every pair used, given then added.
    features: list[FeatureEntry]
    feature_pairs: int
    #: How many of them the user gave.
    feature_pairs_given: int
    joints: int
    joints_outside_target: list[str]
    #: Joints inside the source that the volume map put outside the target, moved inside.
    joints_moved_inside: list[str]
    joint_distance_to_surface_max: float
    patch_area_mismatch: list[PatchMismatch]
    #: Base triangles turned inside out on one mesh (``CrossMap.patch_normal_mismatch``).
    patch_normal_mismatch: list[PatchNormalMismatch]
    vertices_off_main_surface: int
    uv_seam_vertices_split: int
    max_influences: MaxInfluences
    clips: list[str]
    cross_parameterization: CrossStats
    times: TransferTimes
    #: Problems a user must see (e.g. mirrored feature pairs), one sentence each.
    warnings: list[str]
    #: The envelopes the maps ran on, per side, when the character is made of pieces.
    envelope: dict[str, EnvelopeSummary]
    #: The decimated proxies the completion and the maps ran on, per side, for characters with
    #: more main-surface vertices than ``proxy_above``.
    proxy: dict[str, ProxySummary]
    #: Every target part off the mapped surface and the rule that gave it weights.
    parts: list[PartRule]
    rest_pose: RestPoseSummary


class TransferReport(_TransferReportAlways, total=False):
    """``Transfer.report`` (what ``cvp-rs transfer --report`` writes); the last two keys are
    added by :meth:`Transfer.save`, which writes the clips."""

    #: Channels not written (not on a joint, or morph-target weights).
    channels_skipped: int
    #: Factor applied to root translation keys: target size / source size at bind.
    root_translation_scale: float
    #: One-key channels added so that joints a clip does not animate stand as in the source
    #: (``cvp_rs.rest_pose.fill_channels``).
    channels_filled: int


class RegistrationStats(TypedDict):
    """``Registration.stats`` (``cvp_core::register::RegistrationStats``)."""

    stages: int
    steps: int
    #: Largest landmark miss, × the target's bbox diagonal.
    landmark_residual_max: float
    #: Mean / max distance of the registered vertices to the target, × its diagonal.
    mean_distance: float
    max_distance: float
    #: Shares of accepted closest-point matches, source → target and target → source.
    accepted_forward: float
    accepted_backward: float
    #: Whether the warp used the landmarks' affine part (else a rotation and scale fit).
    affine_prealignment: bool


__all__ = [
    "ClipInfo",
    "CrossStats",
    "EnvelopeSummary",
    "ProxySummary",
    "CrossTimes",
    "Distortion",
    "FileInfo",
    "MaxInfluences",
    "MeshInfo",
    "MigrationSmoothing",
    "PartRule",
    "PatchMismatch",
    "RegistrationStats",
    "RestCorrectionEntry",
    "RestPoseSummary",
    "Reprojection",
    "RigInfo",
    "SourceToTargetReprojection",
    "SurfaceSummary",
    "TargetToSourceReprojection",
    "TransferReport",
    "TransferTimes",
]


class ProposedPair(TypedDict):
    """A pair the completion proposed (``cvp_core::complete::ProposedPair``)."""

    name: str
    #: The rule: "tip", "junction", "bendfront" or "bendback".
    kind: str
    #: The source joint the rule read it from.
    joint: int
    #: Source / target main-surface vertices (target −1 when skipped before one was chosen).
    source: int
    target: int
    #: Why it was added, or why it was skipped.
    reason: str
