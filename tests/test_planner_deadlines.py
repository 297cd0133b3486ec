"""The centralized planner's fault-detection deadline, kept incrementally, is the one a full
recomputation over every assigned brick gives: after any message, in any state."""

import math
import random

import pytest
from hypothesis import given, settings, strategies as st

from skymason.mission.config import CrashSpec, MissionConfig, OutageSpec
from skymason.mission.events import EventLog
from skymason.mission.runner import prepare, simulate
from skymason.planner.centralized import CentralizedPlanner
from skymason.planner.geometry import Ned
from skymason.planner.messages import Dropped, Lost, PlaceCheck, Placed, Progress, Task, TaskRequest


def full_deadline(p: CentralizedPlanner) -> float | None:
    """What next_deadline() was: every assigned brick's overdue time, from scratch."""
    memo: dict[int, float] = {}
    t = min((p._overdue_at(b, memo) for b in p.assigned), default=math.inf)
    return None if math.isinf(t) else t


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 10_000), uavs=st.integers(1, 6), progress_aware=st.booleans(),
       margin=st.sampled_from([0.0, 5.0, 30.0]))
def test_incremental_deadline_equals_the_full_recomputation(seed, uavs, progress_aware, margin):
    prep = prepare(MissionConfig(structure=f"gen:segments=2,layers=3,length=3.0,seed={seed % 30}"))
    p = CentralizedPlanner(prep.graph, prep.model, fault_margin_s=margin, silence_s=10.0,
                           progress_aware=progress_aware, seed=seed)
    rng = random.Random(seed)
    now = 0.0
    tasks: dict[int, int] = {}
    for _ in range(120):
        now += rng.choice([0.0, 0.5, 2.0, 8.0, 25.0])
        u = rng.randint(1, uavs)
        r = rng.random()
        b = tasks.get(u)
        if b is None or r < 0.15:
            reply = p.handle(TaskRequest(uav=u, position=Ned(rng.uniform(-20, 0), rng.uniform(-5, 5), -2.0)), now)
            tasks.pop(u, None)
            if isinstance(reply, Task):
                tasks[u] = reply.brick
        elif r < 0.55:
            if p._missing_c[b] == 0 and b not in p.closed:
                p.handle(Placed(uav=u, brick=b), now)
                tasks.pop(u)
            else:
                p.handle(PlaceCheck(uav=u, brick=b), now)
        elif r < 0.75:
            p.handle(Progress(uav=u, brick=b), now)
        elif r < 0.85:
            p.handle(Dropped(uav=u, brick=b), now)
            tasks.pop(u)
        elif r < 0.92:
            p.handle(Lost(uav=u), now)
            tasks.pop(u)
        else:
            p.check(now)
        assert p.next_deadline() == full_deadline(p)


@pytest.mark.parametrize("kw", [
    dict(structure="icuas2020", crashes=(CrashSpec(2, 40.0),)),
    dict(structure="mbzirc2020", uavs=6, outages=(OutageSpec(1, 30.0, 60.0),), link_latency_s=0.5),
    dict(structure="icuas2020", preset_paper=True, crashes=(CrashSpec(1, 50.0),)),
    dict(structure="gen:segments=4,layers=6,length=4,seed=3", uavs=10, crashes=(CrashSpec(3, 100.0),),
         link_timeout_s=None, deconflict=False),  # (96 bricks, 10 UAVs: deconflicted, the full recomputation takes minutes)
])
def test_missions_decide_as_with_the_full_recomputation(kw, monkeypatch):
    import skymason.mission.runner as runner
    from skymason.mission.config import preset

    kw = dict(kw)
    if kw.pop("preset_paper", False):
        kw.update(preset("paper"))

    def run():
        out = []
        for seed in range(3):
            log = EventLog()
            r = simulate(MissionConfig(seed=seed, watch_separation=False, **kw), log=log)
            out.append((r.summary(), log.records))
        return out

    new = run()

    class Full(CentralizedPlanner):
        def next_deadline(self):
            return full_deadline(self)

    monkeypatch.setattr(runner, "CentralizedPlanner", Full)
    assert new == run()
