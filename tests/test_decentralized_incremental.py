"""The incremental communication-less agent decides exactly as the full-walk one did.

:class:`tests.decentralized_reference.ReferenceAgent` is the agent as it was before it became
incremental (every decision walked the whole topological order). Here both see the same
observations: sets that grow as a wall does, sets with holes, sets that lose bricks, simulated
site snapshots; and whole missions run with either."""

import random

import pytest
from hypothesis import given, settings, strategies as st

from skymason.mission.config import CrashSpec, MissionConfig, OutageSpec
from skymason.mission.events import EventLog
from skymason.mission.runner import prepare, simulate
from skymason.planner.decentralized import POLICIES, TAKEOVERS, CommunicationlessAgent
from tests.decentralized_reference import ReferenceAgent
from skymason.vehicles.simulated import SimulatedSite


def _setup(seed: int, uavs: int, given_partition: bool):
    prep = prepare(MissionConfig(structure=f"gen:segments=2,layers=3,length=3.0,seed={seed % 40}", uavs=uavs))
    g = prep.graph
    if given_partition:
        assignment = prep.partition("metis", uavs).assignment  # read-only: shared by the agents
    else:
        rng = random.Random(seed)
        assignment = {b: rng.randint(1, uavs) for b in g.deps}  # a plain dict: each agent its own
    return prep, g, assignment


def _observations(g, rng: random.Random, steps: int, lossy: bool = True):
    """A wall growing in a random feasible order, with now and then holes and (``lossy``) losses."""
    placed: list[int] = []
    on = set()
    for _ in range(steps):
        r = rng.random()
        feasible = sorted(b for b in g.deps if b not in on and all(d in on for d in g.deps[b]))
        if r < 0.1 and on and lossy:  # a lossy view: some bricks disappear
            for b in rng.sample(sorted(on), rng.randint(1, min(3, len(on)))):
                on.discard(b)
        elif r < 0.2:  # a view with holes: a brick whose dependencies are not all seen
            rest = sorted(set(g.deps) - on)
            if rest:
                on.add(rng.choice(rest))
        elif feasible:
            for b in rng.sample(feasible, min(len(feasible), rng.randint(1, 3))):
                on.add(b)
                placed.append(b)
        kind = rng.randrange(3)
        yield frozenset(on) if kind == 0 else (set(on) if kind == 1 else sorted(on))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), uavs=st.integers(1, 5), given_partition=st.booleans())
def test_classification_and_reallocation_match_the_full_walk(seed, uavs, given_partition):
    prep, g, assignment = _setup(seed, uavs, given_partition)
    rng = random.Random(seed)
    agents = [CommunicationlessAgent(u, g, assignment, heuristic="h4") for u in range(1, uavs + 1)]
    refs = [ReferenceAgent(u, g, assignment, heuristic="h4") for u in range(1, uavs + 1)]
    for obs in _observations(g, rng, 40):
        for a, r in zip(agents, refs):
            assert a.classify(obs) == r.classify(obs)
            assert a.estimate(obs) == r.estimate(obs)
            blocked = rng.choice(sorted(g.deps))
            assert a.shortest_path_reallocation(obs, blocked) == r.shortest_path_reallocation(set(obs), blocked)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), uavs=st.integers(1, 5), given_partition=st.booleans(),
       policy=st.sampled_from(POLICIES), takeover=st.sampled_from(TAKEOVERS), heuristic=st.sampled_from(["h0", "h3", "h4"]),
       threshold_s=st.sampled_from([0.0, 2.0, 5.0]))
def test_decisions_match_the_full_walk_step_by_step(seed, uavs, given_partition, policy, takeover, heuristic, threshold_s):
    prep, g, assignment = _setup(seed, uavs, given_partition)
    rng = random.Random(seed)
    kw = dict(policy=policy, takeover=takeover, heuristic=heuristic, threshold_s=threshold_s, seed=seed, liveness_s=6.0)
    agents = [CommunicationlessAgent(u, g, assignment, **kw) for u in range(1, uavs + 1)]
    refs = [ReferenceAgent(u, g, assignment, **kw) for u in range(1, uavs + 1)]
    now = 0.0
    # (with the progress rule, a view that lost a brick and gained another since the last
    # decision, the same size, showed the full-walk agent no progress: see the next test)
    for obs in _observations(g, rng, 60, lossy=takeover == "threshold"):
        now += rng.choice([0.0, 0.5, 1.0, 3.0, 7.0])
        for a, r in zip(agents, refs):
            assert a.decide(obs, now) == r.decide(obs, now)
            assert a.decisions == r.decisions
            if takeover == "progress":
                assert all(a.presumed_failed(u, now) == r.presumed_failed(u, now) for u in range(1, uavs + 1))


def test_a_brick_that_appears_is_progress_even_when_another_disappears():
    """The one difference with the full-walk agent: it compared the sizes of two views before
    it looked for new bricks, so a brick that appeared while another vanished (a lossy view)
    was no sign of life from its owner. The incremental agent sees it."""
    prep, g, assignment = _setup(1, 2, True)
    order = g.topological_order()
    a = CommunicationlessAgent(1, g, assignment, takeover="progress", liveness_s=10.0)
    other = next(b for b in order[2:] if assignment[b] == 2 and set(g.deps[b]) <= set(order[:2]))
    a.decide(frozenset(order[:2]), 0.0)
    a.decide(frozenset([order[0], other]), 8.0)  # order[1] vanished, ``other`` (UAV 2's) appeared
    assert not a.presumed_failed(2, 12.0)


def test_site_snapshots_are_deltas_and_decide_as_sets():
    prep, g, assignment = _setup(3, 3, True)
    site = SimulatedSite(prep.structure, g)
    a = CommunicationlessAgent(2, g, assignment, takeover="progress")
    r = ReferenceAgent(2, g, assignment, takeover="progress")
    first = site.placed_ids()
    assert first == frozenset() and len(first) == 0
    now = 0.0
    for b in g.topological_order():
        site.try_place(b, 1, now)
        snap = site.placed_ids()
        assert snap.changes_since(first) is not None and snap.changes_since(frozenset()) is None
        assert a.decide(snap, now) == r.decide(frozenset(snap), now)
        now += 1.0
    assert snap == frozenset(g.deps) and snap.changes_since(first) == g.topological_order()
    assert hash(snap) == hash(frozenset(g.deps)) and isinstance(snap | {0}, frozenset)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), uavs=st.integers(1, 5), takeover=st.sampled_from(TAKEOVERS),
       policy=st.sampled_from(POLICIES))
def test_agents_sharing_one_site_record_decide_as_the_full_walk(seed, uavs, takeover, policy):
    """Several agents follow one wall's record, each at its own pace (a snapshot taken a while
    ago, the current one, now and then a plain set or a view with a hole), as full-walk agents
    given the same bricks as sets."""
    prep, g, assignment = _setup(seed, uavs, True)
    rng = random.Random(seed)
    site = SimulatedSite(prep.structure, g)
    kw = dict(policy=policy, takeover=takeover, heuristic="h3", threshold_s=3.0, seed=seed, liveness_s=8.0)
    agents = [CommunicationlessAgent(u, g, assignment, **kw) for u in range(1, uavs + 1)]
    refs = [ReferenceAgent(u, g, assignment, **kw) for u in range(1, uavs + 1)]
    snaps = [site.placed_ids()]
    order = g.topological_order()
    now = 0.0
    for _ in range(80):
        now += rng.choice([0.0, 1.0, 4.0])
        if rng.random() < 0.5:
            feasible = [b for b in order if b not in site.placed and all(d in site.placed for d in g.deps[b])]
            if feasible:
                site.try_place(rng.choice(feasible), 1, now)
                snaps.append(site.placed_ids())
        i = rng.randrange(uavs)
        r = rng.random()
        obs = snaps[-1] if r < 0.6 else (rng.choice(snaps) if r < 0.9 else frozenset(rng.choice(snaps)))
        if r > 0.97 and takeover == "threshold":  # a view with a hole (see the lossy-view test for progress)
            obs = frozenset(obs) | {rng.choice(order)}
        assert agents[i].decide(obs, now) == refs[i].decide(frozenset(obs), now)
        assert agents[i].decisions == refs[i].decisions
        assert agents[i].classify(obs) == refs[i].classify(frozenset(obs))


CONFIGS = [
    dict(structure="icuas2020"),
    dict(structure="icuas2020", takeover="progress", policy="unblocking", heuristic="h0", uavs=4),
    dict(structure="icuas2020", crashes=(CrashSpec(2, 40.0),), policy="cautious"),
    dict(structure="mbzirc2020", uavs=5, outages=(OutageSpec(2, 30.0, 45.0),), takeover="progress"),
    dict(structure="mbzirc2020", uavs=10, threshold_s=2.0, link_timeout_s=None, crashes=(CrashSpec(1, 60.0),)),
    dict(structure="gen:segments=4,layers=6,length=4,seed=3", uavs=3, heuristic="h3"),
    dict(structure="gen:segments=4,layers=6,length=4,seed=3", uavs=10, takeover="progress", threshold_s=10.0),
]


@pytest.mark.parametrize("kw", CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items() if k != "structure")
                         or kw["structure"])
def test_whole_missions_match_the_full_walk(kw, monkeypatch):
    import skymason.mission.decentralized_robot as robots

    def run():
        out = []
        for seed in range(3):
            log = EventLog()
            r = simulate(MissionConfig(strategy="decentralized", seed=seed, watch_separation=False, **kw), log=log)
            out.append((r.summary(), log.records))
        return out

    new = run()
    monkeypatch.setattr(robots, "CommunicationlessAgent", ReferenceAgent)
    monkeypatch.setattr(SimulatedSite, "placed_ids", lambda self: frozenset(self.placed))
    assert new == run()
