"""Communication-less, message-free, in parallel (issue 19, item 4): the lanes' visit volumes,
who may be in whose way, and whole missions on generated walls with faults."""

from __future__ import annotations

import random

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from skymason.mission.config import CrashSpec, MissionConfig, OutageSpec
from skymason.mission.events import EventLog
from skymason.mission.runner import simulate
from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.geometry import Ned
from skymason.planner.lanes import LanePlan, pieces_conflict
from skymason.planner.library import load_structure
from skymason.planner.partition import make_partition
from skymason.planner.separation import Separation

SEP = Separation()

walls = st.builds(lambda s, l, m, k, z: f"gen:segments={s},layers={l},length={m},seed={k}" + (",zigzag=1" if z else ""),
                  st.integers(1, 3), st.integers(1, 4), st.sampled_from([1.8, 2.4, 3.0, 4.2, 6.0]), st.integers(0, 99),
                  st.booleans())


def _route(start: Ned, waypoints: list[Ned], steps: int = 12) -> list[Ned]:
    """Points along the straight legs from ``start`` through ``waypoints``."""
    out, here = [start], start
    for w in waypoints:
        for k in range(1, steps + 1):
            f = k / steps
            out.append(Ned(here.north_m + f * (w.north_m - here.north_m), here.east_m + f * (w.east_m - here.east_m),
                           here.down_m + f * (w.down_m - here.down_m)))
        here = w
    return out


def _point(p: Ned) -> tuple[float, float, float, float, float, float]:
    return (p.north_m, p.east_m, p.north_m, p.east_m, p.down_m, p.down_m)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(spec=walls, n=st.integers(2, 10), margin=st.sampled_from([0.05, 1.0]))
def test_waiting_flag_and_lane_points_are_in_nobodys_way(spec, n, margin):
    """Where a UAV waits with a brick (over its foot, at the holding altitude), its flag point,
    its holding point and its lane behind the holding row never come within the separation and
    the margin of another UAV's visit, whatever brick either has: deciding to go down to the flag
    point, or waiting, needs nobody's leave."""
    s = load_structure(spec)
    plan = LanePlan(s, n, SEP, margin_m=margin)
    reach, height = SEP.horizontal_m + margin, SEP.height_m + margin
    rng = random.Random(spec)
    bricks = rng.sample(s.bricks, min(6, len(s.bricks)))
    for k in range(1, n + 1):
        lane = _route(plan.spawn(k), plan.lane_route(k, plan.spawn(k), plan.pad_hover(k)), 4)
        lane += _route(plan.pad_hover(k), plan.lane_route(k, plan.pad_hover(k), plan.holds[k - 1]), 6)
        mine = lane + [p for b in bricks for p in (plan.wait_point(k, b), plan.flag(k, b))]
        assert not any(plan.in_zone(p) for p in lane + [plan.wait_point(k, b) for b in bricks])
        assert all(plan.in_zone(plan.flag(k, b)) for b in bricks)
        for j in range(1, n + 1):
            if j == k:
                continue
            theirs = [q for b in bricks for q in plan.visit_pieces(j, b)]
            for p in mine:
                assert not any(pieces_conflict(_point(p), q, reach, height) for q in theirs), (k, j, p)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(spec=walls, n=st.integers(2, 10), seed=st.integers(0, 10**6), margin=st.sampled_from([0.05, 1.0]))
def test_a_uav_seen_on_its_way_is_in_the_way_whenever_its_visit_may_meet_the_other(spec, n, seed, margin):
    """``blocks`` is conservative: wherever UAV j is seen on its visit to a brick (going to an
    open brick with its dependencies on the wall, or coming back from one placed), if it is said
    not to be in UAV k's way, the rest of j's visit stays clear of k's whole visit."""
    s = load_structure(spec)
    g = AssemblyGraph(s)
    plan = LanePlan(s, n, SEP, margin_m=margin)
    plan.set_dependencies(g.deps)
    rng = random.Random(seed)
    reach, height = SEP.horizontal_m + margin, SEP.height_m + margin
    placed = {b for b in g.order[:rng.randint(0, len(g.order))]}
    k, j = rng.sample(range(1, n + 1), 2)
    mine_b = rng.choice(s.bricks)
    cands = plan.open_feasible(placed)
    theirs_b = s.brick(rng.choice(cands)) if cands and rng.random() < 0.7 else rng.choice(s.bricks)
    going = theirs_b.id in cands
    way_in, way_out = plan.visit(j, theirs_b)
    mine = plan.visit_pieces(k, mine_b)
    if going:  # seen anywhere from its flag point on, its whole visit is still ahead of it
        seen = _route(plan.flag(j, theirs_b), way_in)
        rest: list[tuple[float, float, float, float, float, float]] = plan.visit_pieces(j, theirs_b)
        meets = any(pieces_conflict(p, q, reach, height) for p in mine for q in rest)
        for p in seen:
            if plan.in_zone(p) and not plan.blocks(j, p, k, mine_b, cands):
                assert not meets, (j, p, k)
    else:  # coming back from it: what is left of its way out
        path = _route(way_in[-1], way_out)
        for i, p in enumerate(path):
            if not plan.in_zone(p) or plan.blocks(j, p, k, mine_b, cands):
                continue
            left = path[i:]
            assert not any(pieces_conflict(_point(a), q, reach, height) for a in left for q in mine), (j, p, k)


@pytest.mark.timeout(900)
@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(spec=walls, uavs=st.integers(2, 10), p=st.sampled_from([0.0, 0.25, 0.5]), seed=st.integers(0, 10**6),
       faults=st.lists(st.tuples(st.booleans(), st.floats(0.0, 250.0), st.floats(1.0, 80.0)), max_size=3))
def test_property_communication_less_missions_never_lose_separation_and_finish_if_a_uav_survives(
        spec, uavs, p, seed, faults):
    """Generated walls, 2-10 UAVs, p <= 0.5, up to three faults (crashes and outages, one per
    UAV, never every UAV crashed): no separation loss, no brick placed twice or before its
    dependencies, and the wall complete."""
    victims = random.Random(seed).sample(range(1, uavs + 1), min(len(faults), uavs - 1))
    crashes = tuple(CrashSpec(u, round(t, 1)) for u, (crash, t, _) in zip(victims, faults) if crash)
    outages = tuple(OutageSpec(u, round(t, 1), round(d, 1)) for u, (crash, t, d) in zip(victims, faults) if not crash)
    log = EventLog()
    r = simulate(MissionConfig(structure=spec, uavs=uavs, strategy="decentralized", deconflict=True, fail_prob=p,
                               seed=seed, crashes=crashes, outages=outages, max_mission_s=6000.0), log=log)
    assert r.separation_losses == 0, log.of("separation_loss")[:2]
    assert r.complete, r.end_reason
    placed = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert len(placed) == len(set(placed))
    assert r.extra["premature_placements"] == 0


def _most_at_once(log: EventLog, r) -> int:
    """The most UAVs releasing a brick at the same time."""
    spans = sorted((sp.start_s, sp.end_s) for st_ in r.per_uav for sp in st_.timeline if sp.state == "placing")
    best = 0
    for t0, _ in spans:
        best = max(best, sum(1 for a, b in spans if a <= t0 < b))
    return best


def test_uavs_work_at_once_on_a_long_wall_and_take_turns_on_a_short_one():
    """mbzirc2020 (14 m): zones apart, UAVs release at once; icuas2020 (every slot
    within 3 m of every other): one at a time, by physics."""
    long_log, short_log = EventLog(), EventLog()
    long = simulate(MissionConfig(structure="mbzirc2020", uavs=5, strategy="decentralized", deconflict=True, seed=1,
                                  fail_prob=0.0), log=long_log)
    short = simulate(MissionConfig(structure="icuas2020", uavs=5, strategy="decentralized", deconflict=True, seed=1,
                                   fail_prob=0.0), log=short_log)
    assert long.complete and short.complete and long.separation_losses == 0 == short.separation_losses
    assert _most_at_once(long_log, long) >= 2
    assert _most_at_once(short_log, short) == 1


def test_zones_are_runs_across_the_lanes_and_far_lanes_get_little():
    s = load_structure("mbzirc2020")
    g = AssemblyGraph(s)
    p = make_partition("zones", g, DurationModel(fail_prob=0.25), 3)
    plan = LanePlan(s, 3, SEP)
    across = {u: sorted(plan._across(s.brick(b).pose.position) for b in p.bricks_of(u)) for u in p.uavs}
    assert all(across[u] for u in p.uavs)
    assert across[1][-1] <= across[2][0] + 1e-9 and across[2][-1] <= across[3][0] + 1e-9  # left to right, no overlap
    small = load_structure("icuas2020")
    q = make_partition("zones", AssemblyGraph(small), DurationModel(fail_prob=0.25), 10)
    loads = {u: len(q.bricks_of(u)) for u in q.uavs}
    assert sum(loads.values()) == len(small.bricks)
    assert loads[5] + loads[6] >= len(small.bricks) / 2  # the two lanes over a 2.4 m wall: half of it at least
    assert max(loads[1], loads[2], loads[9], loads[10]) <= 1  # lanes 10+ m off it: a brick at most


def test_a_lane_vehicle_over_one_behind_a_proxy_passes_everything_through():
    """Vehicles that keep to lanes already (behind a recording proxy) are not given a second
    plan's lanes on top: the mission is the same as without the proxy."""
    from skymason.mission.prepared import prepare
    from skymason.mission.runner import run_mission, simulated_fleet
    from skymason.mission.virtual_time import VirtualTimeLoop
    from skymason.vehicles.clock import Clock

    class Proxy:
        def __init__(self, v):
            self._v, self.uav_id = v, v.uav_id

        def __getattr__(self, name):
            return getattr(self._v, name)

    cfg = MissionConfig(structure="icuas2020", uavs=3, strategy="decentralized", deconflict=True, seed=3)
    prep = prepare(cfg)
    loop = VirtualTimeLoop()
    try:
        async def go():
            clock = Clock()
            clock.start()
            site, vs = simulated_fleet(cfg, prep, clock)
            return await run_mission(cfg, vehicles=[Proxy(v) for v in vs], clock=clock, prepared=prep)
        r = loop.run_until_complete(go())
    finally:
        loop.close()
    assert r.complete, r.end_reason
