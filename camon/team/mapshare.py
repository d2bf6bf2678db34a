"""The team's maps on the bus: after each frame a robot puts what its own
map newly holds on team/map/<id> (`MapPatch`), and takes in its
teammates' patches before its next frame (camon.robot.perception.sharing).
In the simulator's turns a robot has every teammate's latest before its own
turn, as with traffic. It is not coordination, and is counted apart
(`maps`)."""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from camon.bus import Bus, Sample
from camon.protocol import MalformedMessage, MapPatch, TeamKeys, decode, encode
from camon.robot.perception.mapping import RESOLUTION
from camon.robot.perception.sharing import unpack
from camon.team.checks import House

if TYPE_CHECKING:
    from camon.team.organization import TeamOrganization

log = logging.getLogger("camon.maps")

PENDING_MAX = 64  # patches held for the robot's next frame; a flood beyond drops the oldest
REACH_M = 7.0  # a frame's window reaches this far past the walls (5 m of depth at the edge of the view)


class MapView:
    """What one robot hears of its teammates' maps, and what it says."""

    def __init__(self, bus: Bus, me: int, house: Callable[[], House], drop: Callable[..., None],
                 lossy: bool = False):
        self.bus = bus
        self.me = me
        self.house = house
        self._drop = drop
        self.lossy = lossy  # as traffic: lossy in realtime, held in the simulator's turns
        self.pending: deque[tuple[int, int, np.ndarray]] = deque(maxlen=PENDING_MAX)
        self.sent = 0
        self._mine: bytes | None = None

    def tell(self, round_: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        self._mine = encode(MapPatch(robot=self.me, round=round_, row=row, col=col, rows=rows, cols=cols,
                                     cells=cells))
        self.bus.put(TeamKeys.map(self.me), self._mine, "map", lossy=self.lossy)
        self.sent += 1

    def on_map(self, s: Sample) -> None:
        try:
            p = decode(s.payload, MapPatch)
        except MalformedMessage as e:
            self._drop(f"{e.reason}_map", "map patch on %s: %s", s.key, e)
            return
        if TeamKeys.sender(s.key) != p.robot:
            self._drop("map_not_from_sender", "map patch of robot %s on %s", p.robot, s.key)
            return
        if p.robot == self.me:
            if s.payload != self._mine:
                self._drop("map_forged", "a map patch in this robot's name it never put")
            return
        house = self.house()
        if not house.robot(p.robot) or not self._in_house(house, p):
            self._drop("map_out_of_house", "map patch of robot %s at cell (%d, %d)", p.robot, p.row, p.col)
            return
        layers = unpack(p.rows, p.cols, p.cells)
        if layers is None:
            self._drop("malformed_map", "map patch of robot %s: cells are not %d by %d", p.robot, p.rows, p.cols)
            return
        self.pending.append((p.row, p.col, layers))

    @staticmethod
    def _in_house(house: House, p: MapPatch) -> bool:
        """The window lies within a frame's reach of the house."""
        if house.bounds is None:
            return True
        x0, y0, x1, y1 = house.bounds
        r = RESOLUTION
        return (x0 - REACH_M <= p.col * r and (p.col + p.cols) * r <= x1 + REACH_M
                and y0 - REACH_M <= p.row * r and (p.row + p.rows) * r <= y1 + REACH_M)

    def take(self) -> list[tuple[int, int, np.ndarray]]:
        """The patches heard since the last call, oldest first."""
        out = list(self.pending)
        self.pending.clear()
        return out


class SharesMaps:
    """The `Team` side of map patches, for a runtime that has a `MapView`:
    independent robots (off the bus) neither put nor hear any."""

    map_view: MapView
    organization: TeamOrganization
    closed: bool

    def map_patches(self) -> list[tuple[int, int, np.ndarray]]:
        return self.map_view.take()

    def tell_map(self, step: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        if self.organization.on_the_bus and not self.closed:
            self.map_view.tell(step, row, col, rows, cols, cells)
