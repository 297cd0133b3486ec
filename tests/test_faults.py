"""skymason faults: the campaign and its checks (issue 9)."""

from skymason.mission.cli import main
from skymason.mission.config import CrashSpec, MissionConfig
from skymason.mission.faults import Scenario, _check, run_campaign, run_scenario, scenario
from skymason.mission.journal import Journal
from skymason.mission.runner import prepare
from skymason.vehicles.simulated import Placement, SimulatedSite

def test_a_small_campaign_breaks_nothing_and_completes_whenever_a_uav_survives():
    t = run_campaign(60, seed=11, jobs=1)
    assert t["scenarios"] == 60 and t["killed_and_resumed"] > 0
    assert t["violations"] == 0 and t["stalls"] == 0 and t["crashes_of_our_code"] == 0, t["examples"]
    assert t["completed_given_a_survivor"] == t["with_a_survivor"] > 0

def test_scenarios_are_seeded_and_varied():
    assert scenario(3, 7) == scenario(3, 7)
    many = [scenario(0, k) for k in range(200)]
    assert {s.cfg.strategy for s in many} == {"centralized", "decentralized"}
    assert any(s.kill_at_event for s in many) and any(s.cfg.crashes for s in many) and any(s.cfg.outages for s in many)
    assert any(s.cfg.link_timeout_s is None for s in many) and len({s.cfg.structure for s in many}) > 20

def test_a_killed_scenario_is_resumed_from_its_journal_and_completes():
    cfg = MissionConfig(uavs=3, seed=4, fail_prob=0.25, crashes=(CrashSpec(2, 80.0),))
    r = run_scenario(Scenario(0, cfg, kill_at_event=40))
    assert r["killed"] and r["complete"] and not r["violations"], r

def test_the_checker_sees_what_it_must():
    """Not vacuous: a brick journaled twice, a premature placement and a journal that
    disagrees with the wall are each reported."""
    prep = prepare(MissionConfig())
    j = Journal.in_memory(["run"])
    first, second = prep.graph.topological_order()[:2]
    for b in (first, first):
        j.record({"t": 1.0, "uav": 1, "event": "place_ok", "brick": b})
    site = SimulatedSite(prep.structure, prep.graph)
    site.placed[first] = Placement(first, 1, 1.0, False)
    site.placed[second] = Placement(second, 1, 1.0, True)

    class R:
        complete = False
        end_reason = "incomplete"
        per_uav = []

    v = _check(prep, j, R(), [site])["violations"]
    assert any("placed twice" in x for x in v) and any("before its dependencies" in x for x in v)
    assert any("journal and wall differ" in x for x in v)

def test_the_cli_prints_the_tally(capsys):
    assert main(["faults", "--runs", "8", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    for k in ("completed given a survivor", "violations", "stalls", "crashes of our code"):
        assert k in out
    assert main(["faults", "--runs", "0"]) == 2
