"""What the parts of a robot share, declared once: the state `Agent.__init__`
sets up, and the parts themselves. Exploration, room search, goal approach
and the team link (`explore`, `rooms`, `goal`, `team_link`) are objects of
their own, each given the robot as an `AgentParts`: it reads this state and
calls the other parts through it, and a type checker holds it to that."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from camon.planning import Planner
    from camon.robot.agent import AgentObservation, AgentStats, TrajectoryStep
    from camon.robot.describe import Describer, RoomDescription
    from camon.robot.explore import Exploration
    from camon.robot.goal import GoalApproach
    from camon.robot.motion import PlanGrid, StuckDetector
    from camon.robot.perception.mapping import SemanticMap
    from camon.robot.perception.rooms import RoomSegmenter
    from camon.robot.perception.topology import Topology
    from camon.robot.rooms import RoomSearch
    from camon.robot.team_link import Team, TeamLink
    from camon.robot.traffic import Avoidance


class AgentParts:
    """The robot's shared state and its parts (annotations only: the values
    are `Agent.__init__`'s)."""

    id: int
    goals: list[str]
    planner: Planner
    team: Team
    explorer: str  # camon (rooms, planner, team) or greedy (nearest frontier)
    max_steps: int
    map: SemanticMap
    topology: Topology
    rooms: RoomSegmenter
    collisions: np.ndarray  # cells marked blocked by a collision, on the map's grid
    _coll_origin: tuple[int, int]
    my_found: set[str]
    rejected: dict[int, int]  # instance -> failed `found`s
    reach: dict[int, float]  # instance -> how near its map to call `found`
    _found_try: tuple[int, float] | None
    _rejected_view: dict[int, int]
    _sighted: set[str]
    locks: list[str]
    target_room: int | None
    done_rooms: set[int]
    panorama_rooms: set[int]
    describer: Describer | None
    room_notes: dict[int, RoomDescription]
    history: list[Any]
    queue: list[tuple[str, str]]  # (action, mode) scripted next actions
    stuck: StuckDetector
    rng: np.random.Generator
    trajectory: list[TrajectoryStep]
    stats: AgentStats
    mode: str
    last_action: str
    step: int
    pose: tuple[float, float, float]
    _frontier: tuple[float, float] | None
    _midterm: tuple[float, float] | None
    _fails: dict[tuple[Any, ...], int]
    _recent: deque[Any]
    _wander: tuple[float, float] | None
    _wander_since: int
    _hold_since: int
    _grid_key: tuple[Any, ...] | None
    _grid_cache: PlanGrid | None
    _fine_until: int
    _coll_marks: int
    _bad_frontiers: list[tuple[float, float]]
    _midterm_since: int
    _midterm_for: tuple[float, float] | None
    _entry: tuple[int, tuple[float, float]] | None
    _yields: int
    _yield_limit: int
    _frontier_since: int
    _labels: np.ndarray
    _last_rooms: int
    _no_decision_until: int
    _last_obs: AgentObservation | None
    teammates_seen: list[tuple[int, float, float]]
    destination: tuple[float, float] | None
    heading: tuple[float, float] | None

    # The parts, each over this state.
    exploration: Exploration
    room_search: RoomSearch
    goal_approach: GoalApproach
    team_link: TeamLink
    avoidance: Avoidance
