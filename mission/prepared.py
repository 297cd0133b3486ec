"""What a mission plan holds that no run changes: the structure, its assembly graph, the
duration model, and the caches computed once per structure (expected lower bounds, offline
partitions). Shared by every run of the same structure in a process."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from skymason.mission.config import MissionConfig
from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.library import load_structure
from skymason.planner.partition import Partition, make_partition
from skymason.planner.structure import Structure

__all__ = ["Prepared", "prepare"]


@dataclass
class Prepared:
    """The parts of a mission that do not change between runs of the same structure."""

    structure: Structure
    graph: AssemblyGraph
    model: DurationModel
    _partitions: dict[tuple[str, int, int, DurationModel, float | None], Partition] = field(default_factory=dict)
    _bounds: dict[tuple[int, DurationModel], float] = field(default_factory=dict)

    def expected_lower_bound_s(self, n: int) -> float:
        """The bound on the expected makespan of ``n`` UAVs (computed once per UAV count)."""
        key = (n, self.model)
        b = self._bounds.get(key)
        if b is None:
            b = self._bounds[key] = self.graph.lower_bound_s(self.model, n)
        return b

    def partition(self, method: str, n: int, seed: int = 0, budget_s: float | None = None) -> Partition:
        """The offline partition (computed once per method, UAV count, seed and time budget:
        it is part of the mission plan made before take-off, not of a run). ``budget_s``:
        wall-clock seconds the search may take (:func:`time.perf_counter`), None for the
        deterministic work-bounded search."""
        key = (method, n, seed, self.model, budget_s)
        p = self._partitions.get(key)
        if p is None:
            p = self._partitions[key] = make_partition(method, self.graph, self.model, n, seed=seed,
                                                       time_budget_s=budget_s,
                                                       clock=None if budget_s is None else time.perf_counter)
        return p


_PREPARED: dict[tuple[str], Prepared] = {}
_PREPARED_OBJECTS: list[Prepared] = []  # the last few structures given as objects (by identity)


def prepare(cfg: MissionConfig) -> Prepared:
    """Load the structure, build its graph and the duration model (cached per structure: by
    name or spec, or by identity for a :class:`Structure` object; a structure never changes)."""
    model = DurationModel(cfg.cruise_speed_m_s, cfg.pick_s, cfg.place_s, cfg.fail_prob, flight=cfg.flight_model)
    if isinstance(cfg.structure, Structure):
        s = cfg.structure
        p = next((q for q in _PREPARED_OBJECTS if q.structure is s), None)
        if p is None:
            p = Prepared(s, AssemblyGraph(s), model)
            _PREPARED_OBJECTS[:] = [p, *_PREPARED_OBJECTS[:3]]
        return Prepared(p.structure, p.graph, model, p._partitions, p._bounds)
    key = (cfg.structure,)
    p = _PREPARED.get(key)
    if p is None:
        s = load_structure(cfg.structure)
        p = _PREPARED[key] = Prepared(s, AssemblyGraph(s), model)
        if len(_PREPARED) > 16:
            _PREPARED.pop(next(iter(_PREPARED)))
    return Prepared(p.structure, p.graph, model, p._partitions, p._bounds)
