"""The team's maps on the bus: after each frame a robot puts what its own
map newly holds on team/map/<id> (`MapPatch`), and takes in its
teammates' patches before its next frame (camon.robot.perception.sharing).
In the simulator's turns a robot has every teammate's latest before its own
turn, as with traffic. It is not coordination, and is counted apart
(`maps`).

Nothing on the transport stops another client putting a well-formed patch
in a robot's name. The robot it names hears it too, as one it never put,
and refutes it on team/unmap/<id> (`MapRefutation`) with its own cells in
that window: teammates forget what they took from it there and take those.
A refutation in its name it never put is answered the same way. At most
REFUTE_MAX windows a step are answered, so a flood costs the robot a few
puts a step, not one for each forgery."""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from camon.bus import Bus, Sample
from camon.protocol import MalformedMessage, MapPatch, MapRefutation, TeamKeys, decode, encode
from camon.robot.perception.mapping import RESOLUTION
from camon.robot.perception.sharing import HeardMap, unpack
from camon.team.checks import House

if TYPE_CHECKING:
    from camon.team.organization import TeamOrganization
    from camon.team.runtime import RuntimeStats

log = logging.getLogger("camon.maps")

PENDING_MAX = 64  # patches held for the robot's next frame; a flood beyond drops the oldest
REFUTE_MAX = 4  # forged windows answered a step; more wait (the oldest beyond a few steps' worth go)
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
        self.pending: deque[HeardMap] = deque(maxlen=PENDING_MAX)
        self.sent = 0
        self.refuted = 0  # refutations this robot put
        # Its own latest puts, to know them back from the bus (a few: an echo
        # may come after the next put when the clock is real).
        self._mine: deque[bytes] = deque(maxlen=4)
        self._my_refutations: deque[bytes] = deque(maxlen=2 * REFUTE_MAX)
        # Windows (row, col, rows, cols) of forgeries in this robot's name, to refute.
        self.owed: deque[tuple[int, int, int, int]] = deque(maxlen=4 * REFUTE_MAX)

    def tell(self, round_: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        data = encode(MapPatch(robot=self.me, round=round_, row=row, col=col, rows=rows, cols=cols, cells=cells))
        self._mine.append(data)
        self.bus.put(TeamKeys.map(self.me), data, "map", lossy=self.lossy)
        self.sent += 1

    def refute(self, round_: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        """Answer a forgery in this robot's name: its own cells in the window."""
        data = encode(MapRefutation(robot=self.me, round=round_, row=row, col=col, rows=rows, cols=cols,
                                    cells=cells))
        self._my_refutations.append(data)
        self.bus.put(TeamKeys.unmap(self.me), data, "map", lossy=self.lossy)
        self.refuted += 1

    def forged(self) -> list[tuple[int, int, int, int]]:
        """The windows of forgeries in this robot's name to refute now (at
        most REFUTE_MAX, each window once)."""
        out: list[tuple[int, int, int, int]] = []
        while self.owed and len(out) < REFUTE_MAX:
            w = self.owed.popleft()
            if w not in out:
                out.append(w)
        return out

    def on_map(self, s: Sample) -> None:
        self._heard(s, MapPatch)

    def on_unmap(self, s: Sample) -> None:
        self._heard(s, MapRefutation)

    def _heard(self, s: Sample, kind: type[MapPatch]) -> None:
        what = "map" if kind is MapPatch else "unmap"
        try:
            p = decode(s.payload, kind)
        except MalformedMessage as e:
            self._drop(f"{e.reason}_{what}", "%s on %s: %s", what, s.key, e)
            return
        if TeamKeys.sender(s.key) != p.robot:
            self._drop(f"{what}_not_from_sender", "%s of robot %s on %s", what, p.robot, s.key)
            return
        if p.robot == self.me:
            mine = s.payload in (self._mine if kind is MapPatch else self._my_refutations)
            if not mine:
                self._drop(f"{what}_forged", "a %s in this robot's name it never put", what)
                self.owed.append((p.row, p.col, p.rows, p.cols))
            return
        house = self.house()
        if not house.robot(p.robot) or not self._in_house(house, p):
            self._drop(f"{what}_out_of_house", "%s of robot %s at cell (%d, %d)", what, p.robot, p.row, p.col)
            return
        layers = unpack(p.rows, p.cols, p.cells)
        if layers is None:
            self._drop(f"malformed_{what}", "%s of robot %s: cells are not %d by %d", what, p.robot, p.rows, p.cols)
            return
        self.pending.append(HeardMap(p.robot, p.row, p.col, layers, kind is MapRefutation))

    @staticmethod
    def _in_house(house: House, p: MapPatch) -> bool:
        """The window lies within a frame's reach of the house."""
        if house.bounds is None:
            return True
        x0, y0, x1, y1 = house.bounds
        r = RESOLUTION
        return (x0 - REACH_M <= p.col * r and (p.col + p.cols) * r <= x1 + REACH_M
                and y0 - REACH_M <= p.row * r and (p.row + p.rows) * r <= y1 + REACH_M)

    def take(self) -> list[HeardMap]:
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
    stats: RuntimeStats
    bus: Bus
    listen: Callable[..., None]

    def listen_maps(self) -> None:
        """Hear the teammates' patches and refutations (`TeamRuntime.start`)."""
        self.listen(self.bus.subscribe(TeamKeys.MAPS, "map"), self.map_view.on_map)
        self.listen(self.bus.subscribe(TeamKeys.UNMAPS, "map"), self.map_view.on_unmap)

    def map_patches(self) -> list[HeardMap]:
        return self.map_view.take()

    def tell_map(self, step: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        if self.organization.on_the_bus and not self.closed:
            self.map_view.tell(step, row, col, rows, cols, cells)

    def forged_maps(self) -> list[tuple[int, int, int, int]]:
        return self.map_view.forged()

    def refute_map(self, step: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        if self.organization.on_the_bus and not self.closed:
            self.map_view.refute(step, row, col, rows, cols, cells)
            self.stats.refutations += 1
