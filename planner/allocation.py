"""An allocation of bricks to UAVs ``1..n`` (:class:`Partition`, paper eq. 7) and its error."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TypeAlias

import networkx as nx

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.errors import SkymasonError
from skymason.planner.structure import Structure

__all__ = ['GraphLike', 'Partition', 'PartitionError']


GraphLike: TypeAlias = "AssemblyGraph | nx.DiGraph[int]"


class PartitionError(SkymasonError, ValueError):
    """A task allocation was asked for something impossible or unknown (bad method name,
    ``n < 1``, an assignment that misses bricks or names UAVs outside ``1..n``)."""


@dataclass(frozen=True)
class Partition:
    """An allocation of bricks to UAVs ``1..n``.

    ``assignment`` maps every brick id to its UAV (read-only), ``n`` is the number of UAVs
    (some may own nothing when there are more UAVs than bricks), ``method`` the name of the
    method that made it.

    >>> p = Partition({1: 1, 2: 2, 3: 1}, n=3, method="hand")
    >>> sorted(p.bricks_of(1)), sorted(p.bricks_of(3))
    ([1, 3], [])
    """

    assignment: Mapping[int, int]
    n: int
    method: str = "given"
    _parts: dict[int, frozenset[int]] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.n, int) or self.n < 1:
            raise PartitionError(f"a partition needs n >= 1 UAVs, got {self.n!r}")
        a = dict(self.assignment)
        bad = sorted({u for u in a.values() if not (isinstance(u, int) and 1 <= u <= self.n)}, key=str)
        if bad:
            raise PartitionError(f"UAV ids must be in 1..{self.n}, got {bad}")
        object.__setattr__(self, "assignment", MappingProxyType(a))
        parts: dict[int, set[int]] = {u: set() for u in range(1, self.n + 1)}
        for b, u in a.items():
            parts[u].add(b)
        self._parts.update({u: frozenset(s) for u, s in parts.items()})

    def __hash__(self) -> int:
        return hash((frozenset(self.assignment.items()), self.n, self.method))

    @property
    def uavs(self) -> range:
        """The UAV ids ``1..n``."""
        return range(1, self.n + 1)

    def bricks_of(self, uav: int) -> frozenset[int]:
        """A_uav: the bricks initially assigned to ``uav`` (empty for an unknown UAV id)."""
        return self._parts.get(uav, frozenset())

    def parts(self) -> dict[int, frozenset[int]]:
        """``{uav: A_uav}`` for every UAV ``1..n``."""
        return dict(self._parts)

    def owner(self, brick: int) -> int:
        """The UAV brick ``brick`` is assigned to (KeyError if unknown)."""
        return self.assignment[brick]

    def loads_s(self, structure: Structure, model: DurationModel) -> dict[int, float]:
        """Expected work of each UAV: the sum of ``model.task_s`` of its bricks, seconds."""
        out = {u: 0.0 for u in self.uavs}
        for b, u in self.assignment.items():
            out[u] += model.task_s(structure, structure.brick(b))
        return out

    def check_complete(self, bricks: Iterable[int]) -> None:
        """Raise :class:`PartitionError` unless every brick of ``bricks`` is assigned and
        nothing else is (eq. 7 with disjoint sets)."""
        want = set(bricks)
        have = set(self.assignment)
        missing, extra = sorted(want - have), sorted(have - want)
        if missing or extra:
            raise PartitionError(
                f"partition is not complete: {len(missing)} unassigned brick(s) {missing[:10]}, "
                f"{len(extra)} unknown brick(s) {extra[:10]}"
            )
