"""The assembly graph: a DAG of dependencies between bricks (paper section II).

Convention (the paper's): an edge ``(b_i, b_j)`` means *b_i depends on b_j*, i.e. b_i can only
be placed after b_j. A brick is *feasible* once all its out-neighbours are placed (eq. 2).

How the three constraints of section II-A become edges (``constraint`` edge attribute, a
set, since one edge can come from several constraints):

1. **Support.** A brick in layer l > 0 depends on every brick it rests on: the bricks of layer
   l - 1 of its segment whose span overlaps its own (by more than 1 µm) and, across a joint
   (an interlocking corner), the bricks of another segment whose top is its bottom and whose
   footprint overlaps its own. Layer 0 lies on the ground or on the segment support. That
   the supports cover the whole brick is checked when the structure is built (rule
   ``unsupported``).
2. **No holes; rows grow from the centre.** A *row* is a maximal run of touching bricks at one
   height. Within a segment, bricks touch end to end (a gap splits a row in two); where two
   segments meet (a corner of an L, a straight joint), bricks of both segments that touch
   at the same height join their runs into one row that runs round the corner
   (see :mod:`skymason.planner.contacts`; not with ``Structure.rows_across_segments = False``). The
   row's *central brick* is the brick whose centre is closest to the row's midpoint, lengths
   measured along the row; when the midpoint falls on a joint, the brick nearer the row's
   start (the segment-origin side; a row starts at its end in the lowest segment). Every
   other brick depends on its neighbour toward the central brick, so a row is always one
   contiguous run growing from its centre, and a hole can never be left behind. (A row that
   branches or closes on itself, e.g. a T joint or a ring, takes as centre the brick with the
   shortest reach to the row's farthest end, and every brick depends on its neighbour on the
   shortest way to it.)
3. **Gripper-length height steps.** With gripper length g and brick height h, let
   k = ceil(g / h). A brick b' k layers above b that touches or overlaps b (in its segment:
   b's span; across a joint: b's footprint) would leave a step of k·h >= g next to b, too
   deep for the gripper to reach b, so b' depends on b. Higher layers follow through
   support, so k layers are enough.

Expert constraints given with the structure (``extra_dependencies``) are added as edges with
constraint ``0``. A cycle is reported as a :class:`~skymason.planner.errors.StructureError`.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable
from typing import Any, TypeVar, cast

import networkx as nx

from skymason.planner.durations import DurationModel
from skymason.planner.errors import StructureError
from skymason.planner.structure import EPS_M, Brick, Structure, height_step_layers, near_in_row

__all__ = ["AssemblyGraph", "central_brick"]

T = TypeVar("T")


def central_brick(row: list[Brick]) -> Brick:
    """The central brick of a row of touching bricks sorted by ``start_m``.

    >>> from skymason.planner.library import icuas2020
    >>> w = icuas2020()
    >>> row = sorted((b for b in w.bricks if b.segment == 1 and b.layer == 0), key=lambda b: b.start_m)
    >>> [b.type.name for b in row], central_brick(row).start_m
    (['GREEN', 'RED', 'GREEN', 'RED', 'GREEN'], 0.9)
    """
    mid = (row[0].start_m + row[-1].end_m) / 2.0
    return min(row, key=lambda b: (round(abs(b.centre_m - mid), 6), b.start_m))


class AssemblyGraph:
    """The assembly graph of a structure, plus the queries the planners need.

    ``graph`` is a networkx ``DiGraph`` over brick ids; ``deps[b]`` (N_G(b)) and
    ``dependents[b]`` are tuples for fast iteration.
    """

    def __init__(self, structure: Structure, *, source: str | None = None) -> None:
        self.structure = structure
        g: nx.DiGraph[int] = nx.DiGraph()
        g.add_nodes_from(b.id for b in structure.bricks)

        def edge(i: int, j: int, c: int) -> None:
            if g.has_edge(i, j):
                g.edges[i, j]["constraint"].add(c)
            else:
                g.add_edge(i, j, constraint={c})

        k = height_step_layers(structure.gripper_length_m)
        contacts = structure.contacts_for(k)
        rows: dict[tuple[int, int], list[Brick]] = {}
        for b in structure.bricks:
            rows.setdefault((b.segment, b.layer), []).append(b)
        for r in rows.values():
            r.sort(key=lambda b: b.start_m)
        starts = {key: [b.start_m for b in r] for key, r in rows.items()}
        # constraint 1: support (near_in_row: a bisection, not a scan of the row below)
        for (seg, layer), row in rows.items():
            below, below_starts = rows.get((seg, layer - 1), []), starts.get((seg, layer - 1), [])
            for b in row:
                for s in near_in_row(below, below_starts, b.start_m, b.end_m):
                    if min(b.end_m, s.end_m) - max(b.start_m, s.start_m) > EPS_M:
                        edge(b.id, s.id, 1)
        for upper, lowers in contacts.rests_on.items():
            for lower, _ in lowers:
                edge(upper, lower, 1)
        # constraint 2: rows (runs joined across segments) grow from their central brick
        for parent, child in _row_growth(structure, rows, contacts.beside):
            edge(child, parent, 2)
        # constraint 3: no step of a gripper length or more next to a brick still to place
        for (seg, layer), row in rows.items():
            above, above_starts = rows.get((seg, layer + k), []), starts.get((seg, layer + k), [])
            for b in row:
                for u in near_in_row(above, above_starts, b.start_m - EPS_M, b.end_m + EPS_M):
                    if u.start_m <= b.end_m + EPS_M and u.end_m >= b.start_m - EPS_M:
                        edge(u.id, b.id, 3)
        for upper, lower, layers in contacts.step:
            if layers == k:
                edge(upper, lower, 3)
        for i, j in structure.extra_dependencies:
            edge(i, j, 0)
        if not nx.is_directed_acyclic_graph(g):
            cycle = nx.find_cycle(g)
            path = " -> ".join(str(u) for u, _ in cycle) + f" -> {cycle[0][0]}"
            raise StructureError(f"dependency cycle {path}", rule="cycle", brick=cycle[0][0], source=source)
        self.graph = g
        self.height_step_layers = k
        self.deps: dict[int, tuple[int, ...]] = {n: tuple(sorted(g.successors(n))) for n in g}
        self.dependents: dict[int, tuple[int, ...]] = {n: tuple(sorted(g.predecessors(n))) for n in g}
        self._order: tuple[int, ...] | None = None
        self._derived: dict[object, object] = {}

    def derived(self, key: object, build: Callable[[], T]) -> T:
        """``build()``, computed once per graph and ``key`` and kept with the graph: what does
        not change during a mission (orders, bounds, heuristic scores, the agents' index) is
        shared by every mission and agent on this graph. A graph is never modified once built."""
        try:
            return self._derived[key]  # type: ignore[return-value]
        except KeyError:
            v = self._derived[key] = build()
            return v

    # -- eq. 2 ------------------------------------------------------------------------------
    def is_feasible(self, brick: int, placed: Collection[int]) -> bool:
        """True if every dependency of ``brick`` is in ``placed`` (N_G(b) ⊆ C)."""
        return all(d in placed for d in self.deps[brick])

    def feasible(self, placed: Collection[int]) -> set[int]:
        """V_feasible (eq. 2) restricted to bricks not yet placed."""
        return {b for b in self.deps if b not in placed and self.is_feasible(b, placed)}

    def violated_constraints(self, brick: int, placed: Collection[int]) -> set[int]:
        """Which constraints (1, 2, 3; 0 = expert) placing ``brick`` now would violate."""
        out: set[int] = set()
        for d in self.deps[brick]:
            if d not in placed:
                out |= self.graph.edges[brick, d]["constraint"]
        return out

    # -- orders and paths -------------------------------------------------------------------
    def topological_order(self) -> list[int]:
        """A placement order respecting every dependency (dependencies first; Kahn's
        algorithm, ties broken by brick id so the order is deterministic). A new list each
        call; :attr:`order` is the same order, computed once per graph."""
        return list(self.order)

    @property
    def order(self) -> tuple[int, ...]:
        """:meth:`topological_order`, computed once and shared (read-only)."""
        if self._order is None:
            self._order = tuple(nx.lexicographical_topological_sort(self.graph.reverse(copy=False)))
        return self._order

    def layers(self) -> list[list[int]]:
        """Bricks grouped in generations: each can be placed once the previous ones are."""
        return [sorted(gen) for gen in nx.topological_generations(self.graph.reverse(copy=False))]

    def conn(self, brick: int) -> set[int]:
        """conn_G(b) (eq. 8): every brick reachable from ``brick``, i.e. all it depends on."""
        out: set[int] = nx.descendants(self.graph, brick)
        return out

    def conn_set(self, bricks: Iterable[int]) -> set[int]:
        """conn_G(A) (eq. 9): the union of conn_G(b) over ``bricks``."""
        out: set[int] = set()
        for b in bricks:
            if b not in out:
                out |= nx.descendants(self.graph, b)
        return out

    def is_order_valid(self, order: Iterable[int]) -> bool:
        """True if each brick in ``order`` comes after all its dependencies."""
        seen: set[int] = set()
        for b in order:
            if not self.is_feasible(b, seen):
                return False
            seen.add(b)
        return True

    def critical_path(self, model: DurationModel) -> tuple[list[int], float]:
        """The longest dependency chain and its expected duration in seconds.

        A chain b_1 -> ... -> b_k (b_k placed first) costs one whole pick-and-place of b_k
        plus one *place* for each later brick: while a brick is being placed, the UAV that
        will place the next one can already fly and pick (a risky allocation), so counting
        a whole task per brick would overstate the bound. Returns ``(bricks in placement
        order, seconds)``.
        """
        s = self.structure
        task = {b.id: model.task_s(s, b) for b in s.bricks}
        h: nx.DiGraph[int] = nx.DiGraph()
        sink = -1
        for u, v in self.graph.edges:
            h.add_edge(u, v, w=model.expected_place_s)
        for b in self.graph.nodes:
            h.add_edge(b, sink, w=task[b])
        path = nx.dag_longest_path(h, weight="w")
        length = sum(h.edges[a, b]["w"] for a, b in zip(path, path[1:]))
        chain = [b for b in path if b != sink]
        return list(reversed(chain)), length

    def total_work_s(self, model: DurationModel) -> float:
        """Sum of the expected pick-and-place durations of every brick, seconds."""
        s = self.structure
        return sum(model.task_s(s, b) for b in s.bricks)

    def lower_bound_s(self, model: DurationModel, n_uavs: int) -> float:
        """max(critical path, total work / n) in expected seconds: no schedule of ``n_uavs``
        UAVs does better on average. A lucky run (few failed grasps) may beat it."""
        if n_uavs < 1:
            raise ValueError("n_uavs must be >= 1")
        chain, work = self.derived(("lower_bound", model), lambda: (self._critical_length_s(model), self.total_work_s(model)))
        return max(chain, work / n_uavs)

    def _critical_length_s(self, model: DurationModel) -> float:
        """The duration of :meth:`critical_path` by one pass over :attr:`order` (no graph
        copy): E(b) = max(task(b), max over b's dependencies d of E(d) + place)."""
        s, place = self.structure, model.expected_place_s
        deps = self.deps
        done: dict[int, float] = {}
        for b in self.order:  # dependencies first
            t = model.task_s(s, s.brick(b))
            for d in deps[b]:
                if done[d] + place > t:
                    t = done[d] + place
            done[b] = t
        return max(done.values(), default=0.0)

    def to_json(self) -> dict[str, Any]:
        """``{"bricks": [...], "edges": [[i, j], ...]}`` as printed by ``skymason graph --json``."""
        bricks = [
            {
                "id": b.id, "type": b.type.name.lower(), "length_m": b.length_m, "segment": b.segment,
                "layer": b.layer, "start_m": round(b.start_m, 6), "end_m": round(b.end_m, 6),
                "height_m": round(b.bottom_m, 6), "top_m": round(b.top_m, 6),
                "pose_ned": [round(b.pose.north_m, 6), round(b.pose.east_m, 6), round(b.pose.down_m, 6)],
                "yaw_rad": round(b.pose.yaw_rad, 6),
            }
            for b in self.structure.bricks
        ]
        edges = sorted([u, v] for u, v in self.graph.edges)
        constraints = {f"{u},{v}": sorted(self.graph.edges[u, v]["constraint"]) for u, v in self.graph.edges}
        return {"structure": self.structure.name, "bricks": bricks, "edges": edges, "edge_constraints": constraints}


def _row_growth(structure: Structure, rows: dict[tuple[int, int], list[Brick]],
                beside: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Constraint 2 as ``(toward_centre, brick)`` pairs: ``brick`` depends on its neighbour
    toward the central brick of its row."""
    out: list[tuple[int, int]] = []
    runs = [run for row in rows.values() for run in _runs(row)]
    run_of = {b.id: i for i, run in enumerate(runs) for b in run}
    joined: nx.Graph[int] = nx.Graph()
    joined.add_nodes_from(range(len(runs)))
    joined.add_edges_from((run_of[a], run_of[b]) for a, b in beside)
    groups = list(nx.connected_components(joined))
    group_of = {i: g for g, group in enumerate(groups) for i in group}
    beside_in: dict[int, list[tuple[int, int]]] = {}
    for a, b in beside:  # each group's joints, without a scan of all joints per group
        beside_in.setdefault(group_of[run_of[a]], []).append((a, b))
    for g, group in enumerate(groups):
        if len(group) == 1:
            run = runs[next(iter(group))]
            c = run.index(central_brick(run))
            out += [(run[i + 1].id, run[i].id) for i in range(c)]
            out += [(run[i - 1].id, run[i].id) for i in range(c + 1, len(run))]
            continue
        row: nx.Graph[int] = nx.Graph()
        for i in group:
            run = runs[i]
            row.add_nodes_from(b.id for b in run)
            row.add_edges_from((a.id, b.id) for a, b in zip(run, run[1:]))
        row.add_edges_from(beside_in.get(g, ()))
        out += _grow_from_centre(structure, row)
    return out


EXACT_CENTRE_MAX_BRICKS = 300
"""Rows joined across segments (not a simple path) of more bricks than this get an
approximate centre for constraint 2, so that building the graph stays near linear."""


def _grow_from_centre(structure: Structure, row: nx.Graph[int]) -> list[tuple[int, int]]:
    """Constraint 2 on a row that spans several segments (``row``: bricks, edges between
    touching neighbours)."""
    def key(b: int) -> tuple[int, float, int]:
        x = structure.brick(b)
        return (x.segment, x.start_m, x.id)

    length = {b: structure.brick(b).length_m for b in row}
    ends = [b for b in row if row.degree(b) <= 1]
    if row.number_of_edges() == row.number_of_nodes() - 1 and len(ends) == 2:  # a simple path
        order = [min(ends, key=key)]
        while len(order) < len(row):
            order.append(next(n for n in row[order[-1]] if len(order) < 2 or n != order[-2]))
        pos, centres = 0.0, []
        for b in order:
            centres.append(pos + length[b] / 2.0)
            pos += length[b]
        c = min(range(len(order)), key=lambda i: (round(abs(centres[i] - pos / 2.0), 6), i))
        return ([(order[i + 1], order[i]) for i in range(c)]
                + [(order[i - 1], order[i]) for i in range(c + 1, len(order))])
    for a, b in row.edges:
        row.edges[a, b]["w"] = (length[a] + length[b]) / 2.0
    if len(row) > EXACT_CENTRE_MAX_BRICKS:
        # The exact centre below costs one shortest-path search per brick (quadratic: a 8,000
        # brick ring took 40 s). Larger rows take the middle of a long path found by two
        # searches (the exact centre on trees, close to it on rings).
        def far(d: dict[int, float]) -> int:
            return max(d, key=lambda x: (round(d[x] + length[x] / 2.0, 6), tuple(-v for v in key(x))))

        u = far(nx.single_source_dijkstra_path_length(row, min(row, key=key), weight="w"))
        # (no target: the distances and the paths; networkx's stubs do not overload on target)
        du, paths_u = cast("tuple[dict[int, float], dict[int, list[int]]]", nx.single_source_dijkstra(row, u, weight="w"))
        path = paths_u[far(du)]
        half = du[path[-1]] / 2.0
        centre = min(path, key=lambda b: (round(abs(du[b] - half), 6), key(b)))
    else:
        reach = {b: max(d + length[x] / 2.0
                        for x, d in nx.single_source_dijkstra_path_length(row, b, weight="w").items())
                 for b in row}
        centre = min(row, key=lambda b: (round(reach[b], 6), key(b)))
    paths = nx.single_source_dijkstra_path(row, centre, weight="w")
    return [(p[-2], b) for b, p in sorted(paths.items(), key=lambda kv: key(kv[0])) if len(p) > 1]


def _runs(row: list[Brick]) -> list[list[Brick]]:
    runs: list[list[Brick]] = [[row[0]]] if row else []
    for a, b in zip(row, row[1:]):
        if b.start_m <= a.end_m + EPS_M:
            runs[-1].append(b)
        else:
            runs.append([b])
    return runs
