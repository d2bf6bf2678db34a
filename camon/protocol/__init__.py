"""The wire: every message of the simulator and the team, the key space, and
the one codec (`encode`, `decode`, which checks the schema version). The
simulator, the dashboard and the launcher depend on this package, not on the
robot."""

from camon.protocol.bounds import COORD_MAX, TEXT_MAX, clamp_text
from camon.protocol.codec import SCHEMA_VERSION, MalformedMessage, Message, OversizeMessage, Record, decode, encode
from camon.protocol.keys import Keys, TeamKeys, wire_kind
from camon.protocol.records import LlmCounts, Option, Proposal, Response, RobotRecord, RoomRecord
from camon.protocol.settings import (
    MAX_GOALS,
    MAX_ROBOTS,
    ROBOT_RADIUS,
    SEARCHED,
    Camera,
    DescriberName,
    Organization,
    PlannerName,
    check_episode,
    robot_seed,
)
from camon.protocol.sim import (
    ACTION_CAUSES,
    HOUSE_SIZES,
    STEP_CAUSES,
    Action,
    ActionName,
    Clock,
    EpisodeInfo,
    EpisodeRequest,
    ErrorReply,
    Frame,
    HouseSize,
    Observation,
    RobotScore,
    RoomInfo,
    Score,
    StepCause,
)
from camon.protocol.team import (
    EPOCH_MAX,
    AskReply,
    AskRequest,
    Claim,
    ClaimWhy,
    Finding,
    GlobalState,
    Interrupt,
    MapPatch,
    MapRefutation,
    Status,
    Telemetry,
    Traffic,
    epoch_for,
    lock_violations,
)

__all__ = [
    "COORD_MAX", "EPOCH_MAX", "HOUSE_SIZES", "TEXT_MAX", "OversizeMessage", "clamp_text", "MAX_GOALS",
    "MAX_ROBOTS", "check_episode",
    "ROBOT_RADIUS", "SCHEMA_VERSION", "SEARCHED", "Action", "ActionName", "ACTION_CAUSES", "STEP_CAUSES", "StepCause",
    "AskReply",
    "AskRequest", "Camera", "Claim", "ClaimWhy", "Clock", "DescriberName", "EpisodeInfo", "EpisodeRequest",
    "ErrorReply", "Finding", "Frame", "GlobalState", "HouseSize", "Interrupt", "Keys", "LlmCounts", "MalformedMessage",
    "MapPatch", "MapRefutation",
    "Message", "Observation", "Option", "Organization", "PlannerName", "Proposal", "Record", "Response", "RobotRecord",
    "RobotScore", "RoomInfo", "RoomRecord", "Score", "Status", "TeamKeys", "Telemetry", "Traffic", "decode", "encode",
    "epoch_for", "lock_violations", "robot_seed", "wire_kind",
]
