"""The team's traffic: every robot's pose and the next stretch of its path,
put on team/traffic/<id> each step before its action, so that a robot plans
around where its teammates are and are about to be (Open-RMF's traffic
schedule, cut down to a few steps ahead). In the simulator's turns a robot
has heard every teammate's latest before its own turn: those earlier in the
round with the step they are taking, those later with the one they took.
It is not coordination, and is counted apart (`traffic`)."""

from __future__ import annotations

import logging
from collections.abc import Callable

from camon.bus import Bus, Sample
from camon.protocol import MalformedMessage, TeamKeys, Traffic, decode, encode
from camon.robot.traffic import Teammate
from camon.team.checks import House

log = logging.getLogger("camon.traffic")

class TrafficView:
    """What one robot hears of its teammates' traffic, and what it says."""

    def __init__(self, bus: Bus, me: int, house: Callable[[], House], clock: Callable[[], float], max_age: float,
                 drop: Callable[..., None], lossy: bool = False):
        self.bus = bus
        # Lossy in realtime: a cut teammate's queue then cannot hold up the
        # router. Held in the simulator's turns, where a teammate's latest
        # must arrive before the next observation (one queue, in order).
        self.lossy = lossy
        self.me = me
        self.house = house  # the episode as the runtime checks messages against it, now
        self.clock = clock
        self.max_age = max_age  # rounds in lockstep, seconds in realtime
        self._drop = drop
        self.heard: dict[int, Teammate] = {}
        self.sent = 0
        self._mine: bytes | None = None

    def tell(self, round_: int, x: float, y: float, yaw: float, path: list[tuple[float, float]],
             yielding: bool = False, goal: tuple[float, float] | None = None) -> None:
        self._mine = encode(Traffic(robot=self.me, round=round_, x=x, y=y, yaw=yaw, path=path, yielding=yielding,
                                    goal=goal))
        self.bus.put(TeamKeys.traffic(self.me), self._mine, "traffic", lossy=self.lossy)
        self.sent += 1

    def on_traffic(self, s: Sample) -> None:
        try:
            t = decode(s.payload, Traffic)
        except MalformedMessage as e:
            self._drop(f"{e.reason}_traffic", "traffic on %s: %s", s.key, e)
            return
        if TeamKeys.sender(s.key) != t.robot:
            self._drop("traffic_not_from_sender", "traffic of robot %s on %s", t.robot, s.key)
            return
        if t.robot == self.me:
            if s.payload != self._mine:
                # Another client's in our name: it lasts until our next step's says where we are.
                self._drop("traffic_forged", "traffic in this robot's name it never put")
            return
        house = self.house()
        points = [(t.x, t.y), *t.path, *([t.goal] if t.goal is not None else [])]
        if not house.robot(t.robot) or not all(house.inside(p) for p in points):
            self._drop("traffic_out_of_house", "traffic of robot %s at (%.1f, %.1f)", t.robot, t.x, t.y)
            return
        # (camon.robot is checked without strict None, so its Optional reads as not: hence the ignore.)
        self.heard[t.robot] = Teammate(t.robot, t.x, t.y, tuple(t.path), self.clock(), t.yielding,
                                       t.goal)  # type: ignore[arg-type]

    def teammates(self, alive: set[int]) -> list[Teammate]:
        """The live teammates heard lately."""
        now = self.clock()
        return [t for rid, t in sorted(self.heard.items()) if rid in alive and now - t.heard_at <= self.max_age]
