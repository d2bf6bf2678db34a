"""What a robot may believe of a team message that decoded: its points in
the house, its goals the episode's, its robots the team's, its S_g no larger
than a house can be. Each check returns the reason word a receiver counts a
drop under, or None. The codec has already refused NaN, infinities and
oversized fields (camon.protocol.bounds); these checks know the episode."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from camon.protocol import AskRequest, GlobalState, Status, lock_violations

ROOMS_MAX = 256  # rooms in S_g or in one robot's status: a house has a few dozen
HOUSE_MARGIN_M = 2.0  # a centroid or a robot's position a little outside the walls is still believable


@dataclass(frozen=True)
class House:
    """The episode as a receiver checks messages against it: the house's
    bounds (x0, y0, x1, y1; None: not known, only the codec's bounds hold),
    the goals and the team's size."""

    goals: tuple[str, ...]
    team_size: int
    bounds: tuple[float, float, float, float] | None = None

    def inside(self, p: tuple[float, float] | None) -> bool:
        if p is None or self.bounds is None:
            return True
        x0, y0, x1, y1 = self.bounds
        m = HOUSE_MARGIN_M
        return x0 - m <= p[0] <= x1 + m and y0 - m <= p[1] <= y1 + m

    def robot(self, rid: int | None) -> bool:
        return rid is None or 0 <= rid < self.team_size

    def all_goals(self, names: Iterable[str]) -> bool:
        return all(g in self.goals for g in names)


def state_problem(state: GlobalState, house: House) -> str | None:
    """What is wrong with S_g from the wire (None: nothing)."""
    double, on_found = lock_violations(state)
    if double or on_found or any(not house.robot(rid) for _, rid in state.locks):
        return "locks"
    if not house.all_goals(g for g, _ in state.locks) or not house.all_goals(state.found):
        return "goals"
    if len(state.rooms) > ROOMS_MAX or any(not house.inside(r.centroid) for r in state.rooms):
        return "rooms"
    if any(not house.robot(r.id) or not house.inside(r.position) or not house.all_goals(r.locks)
           for r in state.robots):
        return "robots"
    return None


def status_problem(st: Status, house: House) -> str | None:
    """What is wrong with a robot's status (in an ask, a reply, a refutation)."""
    if not house.robot(st.robot) or st.record.id != st.robot:
        return "status_robot"
    if not house.inside(st.record.position) or not house.all_goals(st.record.locks):
        return "status_record"
    if not house.all_goals(st.found):
        return "status_goals"
    if len(st.rooms) > ROOMS_MAX or any(not house.inside(r.centroid) for r in st.rooms):
        return "status_rooms"
    return None


def ask_problem(req: AskRequest, house: House) -> str | None:
    """What is wrong with an ask, beyond its asker (checked against the key)."""
    if not house.robot(req.asker) or req.status.robot != req.asker or not house.robot(req.recover_from):
        return "ask_robot"
    if not house.all_goals(req.proposal.locks):
        return "ask_goals"
    return status_problem(req.status, house)
