"""The waypoint graph: the known free space eroded by the robot radius,
thinned to a skeleton, turned into a networkx graph of junctions and ends
whose edges carry their lengths. Spurs under 0.5 m are pruned.

The graph is rebuilt lazily: only when the free space has changed by enough
cells since the last build (or when asked), and only over the known part of
the map, so a robot does not redo it every step. A rebuild is decided at
`update` and done at the first read of `graph` or `nav` after it, from the
map as `update` saw it: the same graph as building it there, but most are
never read (with shared maps the free space grows every step and the
skeleton was a third of a robot's time at 6 robots, 224 builds in an
84-round episode).
"""

from __future__ import annotations

import math

import cv2
import networkx as nx
import numpy as np
from skimage.morphology import skeletonize

from camon.protocol import ROBOT_RADIUS
from camon.robot.perception.mapping import SemanticMap, cell_centres, cells_by_label

MIN_SPUR_M = 0.5
_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def navigable(free: np.ndarray, obstacle: np.ndarray, res: float, radius: float = ROBOT_RADIUS) -> np.ndarray:
    """Cells where the robot's centre fits: known free, farther than `radius`
    from every obstacle cell. Specks of unseen floor inside free space are
    closed first, so they do not punch holes into the skeleton."""
    closed = cv2.morphologyEx(free.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
    closed &= ~obstacle
    if not obstacle.any():
        return closed
    dist = cv2.distanceTransform((~obstacle).astype(np.uint8), cv2.DIST_L2, 5) * res
    return closed & (dist > radius)


def skeleton_graph(nav: np.ndarray, res: float, min_spur_m: float = MIN_SPUR_M) -> nx.Graph:
    """Nodes are cells (row, col) with kind "junction" or "end"; edges have
    `length` in metres and `cells` along the way."""
    sk = skeletonize(nav) if nav.any() else np.zeros_like(nav)
    g = nx.Graph()
    pts = np.argwhere(sk)
    if len(pts) == 0:
        return g
    count = cv2.filter2D(sk.astype(np.uint8), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT) - 1
    count = np.where(sk, count, 0)
    is_node = sk & (count != 2)
    # Neighbouring junction pixels are one junction.
    n_lab, lab = cv2.connectedComponents(is_node.astype(np.uint8), connectivity=8)
    centre: dict[int, tuple[int, int]] = {}
    by_label = cells_by_label(lab, n_lab)
    for k in range(1, n_lab):
        cells = by_label[k - 1]
        mid = cells[np.argmin(((cells - cells.mean(axis=0)) ** 2).sum(axis=1))]
        centre[k] = (int(mid[0]), int(mid[1]))
        kinds = count[cells[:, 0], cells[:, 1]]
        g.add_node(centre[k], kind="end" if len(cells) == 1 and kinds[0] <= 1 else "junction")
    h, w = sk.shape
    visited = np.zeros_like(sk)

    def walk(start_label: int, r: int, c: int, pr: int, pc: int) -> None:
        length = math.hypot(r - pr, c - pc)
        path = [(r, c)]
        prev = (pr, pc)
        cur = (r, c)
        while True:
            if lab[cur] > 0:
                end = lab[cur]
                if end != start_label or len(path) > 2:
                    a, b = centre[start_label], centre[end]
                    if a != b and (not g.has_edge(a, b) or g.edges[a, b]["length"] > length * res):
                        g.add_edge(a, b, length=length * res, cells=path[:-1])
                return
            visited[cur] = True
            nxt = None
            for dr, dc in _NEIGHBOURS:
                q = (cur[0] + dr, cur[1] + dc)
                if 0 <= q[0] < h and 0 <= q[1] < w and sk[q] and q != prev and not visited[q]:
                    if lab[q] > 0 and lab[q] == start_label and len(path) < 2:
                        continue
                    nxt = q
                    if lab[q] > 0:
                        break
            if nxt is None:
                return
            length += math.hypot(nxt[0] - cur[0], nxt[1] - cur[1])
            prev, cur = cur, nxt
            path.append(cur)

    for k in range(1, n_lab):
        for r, c in by_label[k - 1]:
            for dr, dc in _NEIGHBOURS:
                q = (r + dr, c + dc)
                if 0 <= q[0] < h and 0 <= q[1] < w and sk[q] and lab[q] == 0 and not visited[q]:
                    walk(k, q[0], q[1], int(r), int(c))
    # Loops with no junction or end on them: one node stands for the loop.
    rest = sk & ~visited & (lab == 0)
    if rest.any():
        n_loop, loops = cv2.connectedComponents(rest.astype(np.uint8), connectivity=8)
        for k in range(1, n_loop):
            cell = tuple(int(v) for v in np.argwhere(loops == k)[0])
            g.add_node(cell, kind="loop")
    _prune_spurs(g, min_spur_m)
    return g


def _prune_spurs(g: nx.Graph, min_spur_m: float) -> None:
    changed = True
    while changed:
        changed = False
        for n in list(g.nodes):
            if n not in g or g.degree(n) != 1:
                continue
            (m,) = g.neighbors(n)
            if g.degree(m) >= 3 and g.edges[n, m]["length"] < min_spur_m:
                g.remove_node(n)
                changed = True
        # A junction left with two edges is just a bend: merge them.
        for n in list(g.nodes):
            if n in g and g.degree(n) == 2 and g.nodes[n]["kind"] == "junction":
                a, b = list(g.neighbors(n))
                if a == b or g.has_edge(a, b):
                    continue
                e1, e2 = g.edges[a, n], g.edges[n, b]
                cells = list(reversed(e1["cells"])) if e1["cells"] and e1["cells"][0] == a else list(e1["cells"])
                g.add_edge(a, b, length=e1["length"] + e2["length"], cells=cells + [n] + list(e2["cells"]))
                g.remove_node(n)
                changed = True
    for n in g.nodes:
        g.nodes[n]["kind"] = "end" if g.degree(n) <= 1 and g.nodes[n]["kind"] != "loop" else g.nodes[n]["kind"]


class Topology:
    """The waypoint graph of one robot's map, in world coordinates."""

    def __init__(self, radius: float = ROBOT_RADIUS, min_spur_m: float = MIN_SPUR_M, rebuild_cells: int = 200):
        self.radius = radius
        self.min_spur_m = min_spur_m
        self.rebuild_cells = rebuild_cells
        self._graph = nx.Graph()  # nodes: world (x, y) rounded to the cell centre
        self._nav = np.zeros((0, 0), bool)
        self.offset = (0, 0)  # the crop's array offset in the map
        self._built_free = -1
        self._built_version = -1
        self._pending: tuple[np.ndarray, np.ndarray, float, tuple[int, int]] | None = None
        self.builds = 0  # rebuilds decided (`update` returned True)
        self.built = 0  # rebuilds done (read before the next was decided)

    def update(self, smap: SemanticMap, force: bool = False) -> bool:
        """Rebuild if the free space changed enough; True when rebuilt (the
        work is done when the graph is next read)."""
        free_cells = smap.explored_cells
        if not force and (smap.version == self._built_version or
                          abs(free_cells - self._built_free) < self.rebuild_cells):
            return False
        box = smap.known_bbox()
        if box is None:
            return False
        m = int(math.ceil(self.radius / smap.res)) + 2
        h, w = smap.shape
        r0, r1 = max(0, box[0] - m), min(h, box[1] + m)
        c0, c1 = max(0, box[2] - m), min(w, box[3] + m)
        self._pending = (smap.free()[r0:r1, c0:c1], smap.obstacle[r0:r1, c0:c1].copy(), smap.res, smap.origin)
        self.offset = (r0, c0)
        self._built_free = free_cells
        self._built_version = smap.version
        self.builds += 1
        return True

    @property
    def graph(self) -> nx.Graph:
        self.build()
        return self._graph

    @property
    def nav(self) -> np.ndarray:
        self.build()
        return self._nav

    def build(self) -> None:
        """Do the rebuild `update` decided, if not done yet (the first read of `graph` or `nav` does it)."""
        if self._pending is None:
            return
        free, obstacle, res, origin = self._pending
        self._pending = None
        self._nav = navigable(free, obstacle, res, self.radius)
        g = skeleton_graph(self._nav, res, self.min_spur_m)
        r0, c0 = self.offset
        self._graph = nx.Graph()
        for n, data in g.nodes(data=True):
            self._graph.add_node(self._world(res, origin, n), kind=data["kind"], cell=(n[0] + r0, n[1] + c0))
        for a, b, data in g.edges(data=True):
            self._graph.add_edge(self._world(res, origin, a), self._world(res, origin, b), length=data["length"])
        self.built += 1

    def _world(self, res: float, origin: tuple[int, int], cell: tuple[int, int]) -> tuple[float, float]:
        """World (x, y) of a crop cell's centre, in the map as it was at `update`."""
        x, y = cell_centres(cell[0] + self.offset[0], cell[1] + self.offset[1], origin, res)
        return (round(float(x), 3), round(float(y), 3))

    def nearest_node(self, x: float, y: float) -> tuple[float, float] | None:
        if not self.graph:
            return None
        return min(self.graph.nodes, key=lambda n: (n[0] - x) ** 2 + (n[1] - y) ** 2)

    def components(self) -> int:
        return nx.number_connected_components(self.graph) if self.graph else 0
