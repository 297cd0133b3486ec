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


def test_the_campaign_draws_the_issue_20_scenarios():
    """Start-up faults, signals, overlapping outages and spoilt journals are all drawn."""
    from skymason.mission.faults import _overlapping

    many = [scenario(0, k) for k in range(300)]
    assert any(s.startup and any(u.takeoff_refused for u in s.startup) for s in many)
    assert any(s.startup and any(u.never_answers for u in s.startup) for s in many)
    assert any(s.stop_after_s is not None for s in many)
    assert any(_overlapping(s.cfg) for s in many)
    assert {s.corrupt for s in many if s.corrupt} >= {"bytes", "truncate", "unknown_brick", "twice"}


def test_a_take_off_refused_after_others_are_up_leaves_nobody_in_the_air():
    """UAV 2's take-off fails half-way while UAVs 1 and 3 are up: the start-up ends refused,
    and every UAV that may have left the ground is brought down (the simulated wall's judge:
    the vehicles' own airborne state)."""
    from skymason.vehicles.simulated import StartUp

    cfg = MissionConfig(uavs=3, seed=4)
    ups = (StartUp(1.0, takeoff_s=3.0), StartUp(2.0, takeoff_s=8.0, takeoff_refused=True), StartUp(0.5, takeoff_s=2.0))
    r = run_scenario(Scenario(0, cfg, startup=ups))
    assert r["ended_at_start_up"] and not r["complete"] and not r["stall"], r
    assert r["left_airborne"] == [] and r["airborne_out_of_reach"] == [], r


def test_a_stop_during_start_up_and_one_in_flight_both_leave_nobody_in_the_air():
    from skymason.vehicles.simulated import StartUp

    cfg = MissionConfig(uavs=3, seed=4, fail_prob=0.25)
    ups = tuple(StartUp(1.0 * k, takeoff_s=6.0) for k in range(1, 4))
    during = run_scenario(Scenario(0, cfg, startup=ups, stop_after_s=5.0))
    assert during["stopped"] and during["left_airborne"] == [], during
    flying = run_scenario(Scenario(0, cfg, startup=ups, stop_after_s=60.0))
    assert flying["stopped"] and not flying["ended_at_start_up"] and flying["left_airborne"] == [], flying


def test_two_overlapping_outages_of_one_uav_end_in_its_rejoin():
    """The issue's reproducer: UAV 4 out 55.9-153.3 s and again 134.5-186.5 s (130 s in all,
    past the 120 s rejoin window). It ended 'all UAVs lost' in 9 campaign runs with a UAV
    alive; now it rejoins while the others work, and the wall is complete."""
    from skymason.mission.config import OutageSpec
    from skymason.mission.events import EventLog
    from skymason.mission.runner import simulate

    cfg = MissionConfig(structure="mbzirc2020", uavs=4, seed=65572, strategy="decentralized", fail_prob=0.25,
                        outages=(OutageSpec(4, 55.9, 97.4), OutageSpec(4, 134.5, 52.0)))
    log = EventLog()
    r = simulate(cfg, log=log)
    assert r.complete and not r.per_uav[3].lost
    assert [e["event"] for e in log.records if e["uav"] == 4 and e["event"] in ("lost", "rejoined")] == ["lost", "rejoined"]
    assert not [e for e in log.records if e["event"] == "crashed"]  # an outage is not logged as a crash
