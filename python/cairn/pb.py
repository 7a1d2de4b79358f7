"""Every message and enum of the ``cairn.v1`` API under one name:
``from cairn import pb; pb.HeightMap(...)``.

The generated modules themselves are ``cairn.v1.<file>_pb2`` (messages) and
``cairn.v1.planner_pb2_grpc`` (the ``PlannerStub``), generated from
``proto/cairn/v1/*.proto`` by ``build_stubs.py``.
"""

try:
    from cairn.v1 import PROTO_SHA256
    from cairn.v1.geometry_pb2 import HeightMap, Mesh, MeshFile, Plane, PointCloud, Pose, Pose2D, Quaternion, Vec2, Vec3
except ModuleNotFoundError as e:  # pragma: no cover - a source checkout without stubs
    if e.name is None or not e.name.startswith("cairn.v1"):
        raise
    raise ImportError(
        "the generated gRPC stubs (cairn.v1) are missing: install the package "
        "(pip install ./python) or generate them in place (make -C python stubs)"
    ) from e

from cairn.v1.mars_pb2 import CheckNavigabilityRequest, Corridor, GetMarsGapRequest, MarsGap, Navigability, Path
from cairn.v1.params_pb2 import FilterParameters, MarsParameters, Parameters, PlacementNoise, SearchParameters
from cairn.v1.placement_pb2 import (
    PLACEMENT_OUTCOME_FAILED_DEPOSITION,
    PLACEMENT_OUTCOME_FAILED_PICKUP,
    PLACEMENT_OUTCOME_PLACED,
    PLACEMENT_OUTCOME_UNSPECIFIED,
    EstimatePlacementNoiseRequest,
    ListPlacementsRequest,
    ListPlacementsResponse,
    PlacementNoiseEstimate,
    PlacementOutcome,
    PlacementReport,
    ReportPlacementRequest,
)
from cairn.v1.plan_pb2 import (
    CANDIDATE_STAGE_UNSPECIFIED,
    CANDIDATE_STAGE_NO_CONTACT,
    CANDIDATE_STAGE_OFF_MAP,
    CANDIDATE_STAGE_FELL_THROUGH,
    CANDIDATE_STAGE_LEFT_PATCH,
    CANDIDATE_STAGE_UNSETTLED,
    CANDIDATE_STAGE_OUTSIDE_CORRIDOR,
    CANDIDATE_STAGE_ABOVE_MARS,
    CANDIDATE_STAGE_FILTER_1,
    CANDIDATE_STAGE_FILTER_2,
    CANDIDATE_STAGE_FILTER_3,
    CANDIDATE_STAGE_FILTER_4,
    CANDIDATE_STAGE_FILTER_5,
    CANDIDATE_STAGE_RANKED,
    CANDIDATE_STAGE_MOVED_STONE,
    CANDIDATE_STAGE_CUT_OFF_REACH,
    CANDIDATE_STAGE_SETTLE_DROP,
    Candidate,
    CandidateStage,
    DepositionPlan,
    FilterCounts,
    GetPlanRequest,
    PhaseTimings,
    PlanDepositionRequest,
    RankedPose,
    SearchCounts,
    StoneAttempt,
)
from cairn.v1.planner_pb2_grpc import PlannerStub
from cairn.v1.robot_pb2 import (
    WRIST_FREE,
    WRIST_UNSPECIFIED,
    WRIST_YAW_ONLY,
    ArmModel,
    CellSet,
    Polygon,
    RobotModel,
    TargetArea,
    Wrist,
)
from cairn.v1.site_pb2 import (
    STRUCTURE_CAUSE_INITIAL_SCAN,
    STRUCTURE_CAUSE_PLACEMENT,
    STRUCTURE_CAUSE_RESCAN,
    STRUCTURE_CAUSE_UNSPECIFIED,
    CreateSiteRequest,
    DeleteSiteRequest,
    DeleteSiteResponse,
    GetSiteRequest,
    GetStructureRequest,
    ListSitesRequest,
    ListSitesResponse,
    Site,
    Structure,
    StructureCause,
    UpdateStructureRequest,
)
from cairn.v1.stone_pb2 import (
    COLLISION_KIND_CONVEX_DECOMPOSITION,
    COLLISION_KIND_CONVEX_HULL,
    COLLISION_KIND_UNSPECIFIED,
    STONE_SOURCE_MESH,
    STONE_SOURCE_SCAN,
    STONE_SOURCE_UNSPECIFIED,
    CollisionKind,
    GetStoneRequest,
    ListStonesRequest,
    ListStonesResponse,
    Morphology,
    RegisterStoneRequest,
    Stone,
    StoneScan,
    StoneSource,
)

__all__ = [
    "PROTO_SHA256",
    "PlannerStub",
    # geometry
    "HeightMap", "Mesh", "MeshFile", "Plane", "PointCloud", "Pose", "Pose2D", "Quaternion", "Vec2", "Vec3",
    # mars
    "CheckNavigabilityRequest", "Corridor", "GetMarsGapRequest", "MarsGap", "Navigability", "Path",
    # params
    "FilterParameters", "MarsParameters", "Parameters", "PlacementNoise", "SearchParameters",
    # placement
    "PLACEMENT_OUTCOME_UNSPECIFIED", "PLACEMENT_OUTCOME_PLACED", "PLACEMENT_OUTCOME_FAILED_PICKUP",
    "PLACEMENT_OUTCOME_FAILED_DEPOSITION",
    "EstimatePlacementNoiseRequest", "ListPlacementsRequest", "ListPlacementsResponse", "PlacementNoiseEstimate", "PlacementOutcome",
    "PlacementReport", "ReportPlacementRequest",
    # plan
    "CANDIDATE_STAGE_UNSPECIFIED", "CANDIDATE_STAGE_NO_CONTACT", "CANDIDATE_STAGE_OFF_MAP", "CANDIDATE_STAGE_FELL_THROUGH", "CANDIDATE_STAGE_LEFT_PATCH", "CANDIDATE_STAGE_UNSETTLED", "CANDIDATE_STAGE_OUTSIDE_CORRIDOR", "CANDIDATE_STAGE_ABOVE_MARS", "CANDIDATE_STAGE_FILTER_1", "CANDIDATE_STAGE_FILTER_2", "CANDIDATE_STAGE_FILTER_3", "CANDIDATE_STAGE_FILTER_4", "CANDIDATE_STAGE_FILTER_5", "CANDIDATE_STAGE_RANKED",
    "CANDIDATE_STAGE_MOVED_STONE", "CANDIDATE_STAGE_CUT_OFF_REACH", "CANDIDATE_STAGE_SETTLE_DROP",
    "Candidate", "CandidateStage", "DepositionPlan", "FilterCounts", "GetPlanRequest", "PhaseTimings", "PlanDepositionRequest", "RankedPose",
    "SearchCounts", "StoneAttempt",
    # robot
    "ArmModel", "CellSet", "Polygon", "RobotModel", "TargetArea",
    "Wrist", "WRIST_UNSPECIFIED", "WRIST_YAW_ONLY", "WRIST_FREE",
    # site
    "STRUCTURE_CAUSE_UNSPECIFIED", "STRUCTURE_CAUSE_INITIAL_SCAN", "STRUCTURE_CAUSE_PLACEMENT",
    "STRUCTURE_CAUSE_RESCAN",
    "CreateSiteRequest", "DeleteSiteRequest", "DeleteSiteResponse", "GetSiteRequest", "GetStructureRequest",
    "ListSitesRequest", "ListSitesResponse", "Site", "Structure", "StructureCause", "UpdateStructureRequest",
    # stone
    "COLLISION_KIND_UNSPECIFIED", "COLLISION_KIND_CONVEX_HULL", "COLLISION_KIND_CONVEX_DECOMPOSITION",
    "STONE_SOURCE_UNSPECIFIED", "STONE_SOURCE_MESH", "STONE_SOURCE_SCAN",
    "CollisionKind", "GetStoneRequest", "ListStonesRequest", "ListStonesResponse", "Morphology",
    "RegisterStoneRequest", "Stone", "StoneScan", "StoneSource",
]  # fmt: skip
