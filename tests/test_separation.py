"""The separation model: protected volumes, losses, minimum separation (issue 10, 'see it')."""

import asyncio
import math

import pytest

from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.runner import simulate
from skymason.planner.geometry import Ned
from skymason.planner.separation import Separation, SeparationMonitor


def _monitor():
    return SeparationMonitor(Separation(radius_m=1.5, height_m=2.0))


def test_crossing_paths_are_a_loss_with_the_exact_closest_approach():
    m = _monitor()
    m.place(1, 0.0, Ned(-10, 0, -3))
    m.place(2, 0.0, Ned(0, -10, -3.5))
    m.move(1, 0.0, Ned(10, 0, -3), 10.0)  # north at 2 m/s
    m.move(2, 0.0, Ned(0, 10, -3.5), 10.0)  # east at 2 m/s, 0.5 m lower: they cross at t = 5
    [loss] = m.close(20.0)
    assert (loss.a, loss.b) == (1, 2) and loss.distance_m == pytest.approx(0.0, abs=1e-9)
    # overlap while |(2t-10, -(2t-10))| < 3, i.e. |t - 5| < 3 / (2 sqrt 2)
    half = 3.0 / (2 * math.sqrt(2))
    assert loss.start_s == pytest.approx(5 - half) and loss.end_s == pytest.approx(5 + half)
    assert loss.where.north_m == pytest.approx(0.0) and m.min_distance_m == pytest.approx(0.0, abs=1e-9)


def test_the_same_pad_at_the_same_time_and_not_at_another_time():
    m = _monitor()
    pad = Ned(0, 0, -2)
    m.place(1, 0.0, pad)
    m.place(2, 0.0, Ned(20, 0, -2))
    m.move(2, 0.0, pad, 10.0)  # arrives while UAV 1 still hovers there
    m.remove(1, 12.0)  # UAV 1 lands
    losses = m.close(30.0)
    assert len(losses) == 1 and losses[0].end_s == pytest.approx(12.0)
    m2 = _monitor()
    m2.place(1, 0.0, pad)
    m2.remove(1, 5.0)
    m2.place(2, 6.0, Ned(20, 0, -2))
    m2.move(2, 6.0, pad, 16.0)
    assert m2.close(30.0) == []


def test_adjacent_slots_and_layers_apart():
    m = _monitor()
    m.place(1, 0.0, Ned(0, 0, -1))
    m.place(2, 0.0, Ned(0, 2.5, -1))  # neighbouring slots 2.5 m apart: closer than 3 m
    m.place(3, 0.0, Ned(0, 5.5, -1))  # 3 m from UAV 2: just clear
    m.place(4, 0.0, Ned(0, 0, -3.5))  # above UAV 1 by 2.5 m: clear vertically
    losses = m.close(5.0)
    assert [(x.a, x.b) for x in losses] == [(1, 2)]
    assert m.min_distance_m == pytest.approx(2.5)


def test_separation_must_be_sane():
    with pytest.raises(ValueError):
        Separation(radius_m=0.0)
    with pytest.raises(ValueError):
        Separation(height_m=math.inf)


def test_the_undeconflicted_default_mission_loses_separation_and_says_where():
    """The issue's finding, now visible: icuas2020, 3 UAVs, seed 0, one stock point."""
    log = EventLog()
    # the paper's (formerly the default) mission, undeconflicted on purpose: deconflict is
    # MissionConfig's default now, so it is asked for explicitly
    r = simulate(MissionConfig(deconflict=False), log=log)
    losses = log.of("separation_loss")
    assert r.separation_losses == len(losses) > 10 and r.min_separation_m < 0.5
    e = losses[0]
    assert {"uav", "other", "at_s", "distance_m", "where"} <= e.keys() and e["uav"] < e["other"]
    assert r.summary()["separation_losses"] == r.separation_losses


def test_one_uav_never_loses_separation():
    r = simulate(MissionConfig(uavs=1))
    assert r.separation_losses == 0 and r.min_separation_m is None


@pytest.mark.asyncio
async def test_the_mock_observes_losses_itself_and_can_crash_colliders():
    """The mock's own monitor (not the mission's): two vehicles flown into one point."""
    from skymason.mock_autopilot.fleet import MockFleet
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.mavlink import MavlinkVehicle
    from skymason.vehicles.mavlink_link import MavlinkLink

    async with MockFleet(n=2, speedup=20.0, collision_radius_m=0.5) as fleet:
        clock = Clock(20.0)
        links = [await MavlinkLink(u, clock).open() for u in fleet.connection_strings]
        try:
            vs = [MavlinkVehicle(link, k, origin=fleet.site_origin) for k, link in enumerate(links, 1)]
            await asyncio.gather(*(v.start() for v in vs))
            assert fleet.separation_losses == []  # spawned 3 m apart, climbed straight up
            target = Ned(10.0, 1.5, -3.0)
            await asyncio.gather(*(v.fly_to(target) for v in vs), return_exceptions=True)
            await asyncio.sleep(0.3)
        finally:
            for link in links:
                await link.close()
    assert len(fleet.separation_losses) >= 1 and fleet.min_separation_m < 0.5
    assert fleet.collisions and all(v.crashed for v in fleet.vehicles)


# -- prevention: --deconflict (simulated vehicles) ------------------------------------------------
def _two(deconflict, structure=None):
    from skymason.mission.runner import prepare, simulated_fleet
    from skymason.vehicles.clock import Clock

    cfg = MissionConfig(uavs=2, deconflict=deconflict, fail_prob=0.0, **({"structure": structure} if structure else {}))
    prep = prepare(cfg)
    clock = Clock()
    site, vs = simulated_fleet(cfg, prep, clock)
    site.airspace = SeparationMonitor(Separation(cfg.separation_m, cfg.separation_height_m))
    return prep, clock, site, vs


@pytest.mark.parametrize("deconflict", [False, True])
def test_hand_made_scenarios_lose_separation_only_without_deconfliction(deconflict):
    """Two UAVs sent to adjacent slots, to the same stock point, and across each other's path:
    the monitor reports losses without deconfliction and none with it."""
    from skymason.mission.virtual_time import VirtualTimeLoop

    prep, clock, site, (a, b) = _two(deconflict)
    s = prep.structure
    b1, b2 = s.bricks[0], s.bricks[1]  # neighbours in the first row

    async def go():
        # both to the stock (deconflicted: each to its own pick pad, as a fetch does)
        await asyncio.gather(*(v.fly_to((getattr(v, "pick_pad", None) or s.stock).above(2.0)) for v in (a, b)))
        await asyncio.gather(a.place(b1), b.place(b2))  # adjacent slots
        far_a, far_b = Ned(-20, -10, -4), Ned(-20, 10, -4)
        await asyncio.gather(a.fly_to(far_b), b.fly_to(far_a))  # crossing paths
        site.airspace.close(clock.now())

    loop = VirtualTimeLoop()
    try:
        loop.run_until_complete(go())
    finally:
        loop.close()
    losses = site.airspace.losses
    if deconflict:
        assert losses == [] and site.airspace.min_distance_m >= 3.0
    else:
        assert losses and site.airspace.min_distance_m < 0.5


def test_deconflicted_missions_keep_every_uav_apart_on_both_walls():
    for structure in ("icuas2020", "mbzirc2020"):
        for strategy in ("centralized", "decentralized"):
            r = simulate(MissionConfig(structure=structure, uavs=5, strategy=strategy, deconflict=True))
            assert r.complete and r.separation_losses == 0 and r.min_separation_m >= 3.0, (structure, strategy)


from hypothesis import HealthCheck, Phase, example, given, settings, strategies as st  # noqa: E402


@pytest.mark.timeout(900)  # ~100 s on an idle 2-core machine: 29 whole missions of up to 10 UAVs
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True,
          phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(segments=st.integers(1, 2), layers=st.integers(1, 3), length=st.sampled_from([2.4, 3.0, 4.2]),
       wall_seed=st.integers(0, 50), uavs=st.integers(2, 10), p=st.sampled_from([0.0, 0.25, 0.5]),
       strategy=st.sampled_from(["centralized", "decentralized"]), seed=st.integers(0, 1000),
       crash=st.one_of(st.none(), st.tuples(st.integers(1, 10), st.floats(0.0, 200.0))),
       outage=st.one_of(st.none(), st.tuples(st.integers(1, 10), st.floats(0.0, 200.0), st.floats(1.0, 60.0))))
# a grant made as a schedule lost separation here: UAV 10's outage stretched its flight past
# the time its airspace was promised to UAV 9 (reservations are swept volumes since)
@example(segments=1, layers=1, length=4.2, wall_seed=32, uavs=10, p=0.0, strategy="centralized", seed=30, crash=None,
         outage=(10, 66.3905622242131, 15.689095936040552))
# communication-less: a UAV stopped by an outage on its way down into the wall zone, after the
# others had looked (the flag point and its deadline since)
@example(segments=2, layers=4, length=3.0, wall_seed=61, uavs=6, p=0.5, strategy="decentralized", seed=500, crash=None,
         outage=(5, 212.0, 50.8))
@example(segments=2, layers=1, length=6.0, wall_seed=53, uavs=8, p=0.25, strategy="decentralized", seed=918,
         crash=None, outage=(4, 190.5, 31.6))
# centralized: a UAV rejoining after an outage gives up the rest of its cut-short route
@example(segments=1, layers=4, length=3.0, wall_seed=74, uavs=7, p=0.25, strategy="centralized", seed=2276, crash=None,
         outage=(5, 29.6, 14.9))
def test_property_deconfliction_never_loses_separation_and_places_each_brick_once(
        segments, layers, length, wall_seed, uavs, p, strategy, seed, crash, outage):
    from skymason.mission.config import CrashSpec, OutageSpec

    crashes = (CrashSpec(min(crash[0], uavs), round(crash[1], 1)),) if crash else ()
    outages = (OutageSpec(min(outage[0], uavs), round(outage[1], 1), round(outage[2], 1)),) if outage else ()
    if crashes and outages and crashes[0].uav == outages[0].uav:
        outages = ()
    log = EventLog()
    r = simulate(MissionConfig(structure=f"gen:segments={segments},layers={layers},length={length},seed={wall_seed}",
                               uavs=uavs, strategy=strategy, fail_prob=p, seed=seed, crashes=crashes, outages=outages,
                               deconflict=True, max_mission_s=4000.0), log=log)
    assert r.separation_losses == 0, log.of("separation_loss")[:2]
    if not crashes:  # nobody lost for good: deconfliction must not keep the wall from being finished
        assert r.complete, r.summary()["end_reason"]
    placed = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert len(placed) == len(set(placed))
    assert r.extra["premature_placements"] == 0  # (a release on a filled slot lets the brick fall: no placement)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(moves=st.lists(st.tuples(st.integers(1, 5), st.floats(-8, 8), st.floats(-8, 8), st.floats(-6, 0),
                                st.floats(0.05, 3.0)), min_size=5, max_size=60))
def test_checking_only_the_moved_uavs_pairs_finds_what_checking_every_pair_finds(moves):
    """The monitor checks a UAV's pairs when it moves (N pairs a report), the rest lazily, and
    skips pairs whose bounding boxes are far apart; the eager reference checks every pair at
    every move, exactly. Same losses, same closest approach."""
    import skymason.planner.separation as sep_mod

    lazy, eager = _monitor(), _monitor()
    far = sep_mod._far_apart

    def exact(m, f):
        sep_mod._far_apart = lambda *a: False
        try:
            f(m)
        finally:
            sep_mod._far_apart = far

    t = 0.0
    for uav, n, e, d, dt in moves:
        p = Ned(n, e, d)
        exact(eager, lambda m: m.check_until(t))
        lazy.move(uav, t, p, t + dt)
        exact(eager, lambda m: m.move(uav, t, p, t + dt))
        t += dt / 2
    a = lazy.close(t + 5.0)
    b = []
    exact(eager, lambda m: b.extend(m.close(t + 5.0)))
    assert [(x.a, x.b, round(x.start_s, 9), round(x.end_s, 9)) for x in a] == \
        [(x.a, x.b, round(x.start_s, 9), round(x.end_s, 9)) for x in b]
    # (to a micrometre: two UAVs through the same point give 0.0 one way and 1e-8 m the other,
    # the closest approach found in a different order of float operations)
    assert lazy.min_distance_m == pytest.approx(eager.min_distance_m, abs=1e-6)
