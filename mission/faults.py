"""``skymason faults``: a seeded campaign of missions under faults, checked after every run.

Scenario ``k`` of campaign seed ``s`` is drawn from ``random.Random(f"{s}/faults/{k}")``: the
strategy, the structure (the paper's wall, its split variant, generated walls of 1-3 segments
and 1-4 layers), 1-10 UAVs (2-10 in nine of ten), the failure probability p (0-0.9), crashes
and outages of random UAVs at random times, the link time-out (3 s, or none: failures seen
only by the planner's beliefs, the paper's setting), deconfliction on (the default) or off
(one in four), and, in a quarter of them, a *kill*: the process dies at a
random event (its journal stops there, :attr:`~skymason.mission.journal.Journal.frozen`) and the
mission is resumed from the journal on a fresh fleet, as ``skymason run --resume`` does.

After every run the invariants are checked against the simulated wall, not against what the
robots said:

- every brick placed at most once (one ``place_ok`` per brick, no release on a filled slot
  accepted as a placement);
- never before its dependencies (the wall's own record of premature placements, and the
  order of the journal's placements on the assembly graph);
- the journal equal to the site: the bricks it says placed are the bricks on the wall;
- deconflicted, no separation loss (the site's own watch of the protected volumes).

Outcomes: *completed*; *completed given a survivor* (a UAV that neither crashed, stayed out
after an outage, nor retired its gripper is left at the end: the wall must then be complete);
*violations* (an invariant broken); *stalls* (a survivor left and the wall incomplete: the
mission stopped at its time limit or its stall time-out); *hangs* (missions that ran into
their time limit instead of ending by themselves); *crashes of our code* (an exception
out of the mission). ``--mock N`` adds N scenarios flown over MAVLink against the mock
autopilot, with packet loss.
"""

from __future__ import annotations

import asyncio
import json
import random
import traceback
from collections import Counter
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from skymason.mission.config import CrashSpec, MissionConfig, OutageSpec
from skymason.mission.events import EventLog
from skymason.mission.journal import Journal, JournalError
from skymason.vehicles.simulated import StartUp

if TYPE_CHECKING:
    from skymason.mission.metrics import MissionResult
    from skymason.vehicles.base import Vehicle
    from skymason.vehicles.simulated import SimulatedSite

__all__ = ["Scenario", "scenario", "run_scenario", "run_campaign", "format_campaign"]

STRUCTURES = ("icuas2020", "icuas2020-split")

CORRUPTIONS = ("bytes", "truncate", "unknown_brick", "unknown_uav", "twice", "readonly")
"""How a killed mission's journal is spoilt before its resume (:class:`Scenario`)."""


@dataclass(frozen=True)
class Scenario:
    """One campaign mission: its config and, if it is killed, the event index of the kill;
    ``startup`` (one per UAV) gives the vehicles a start-up of their own, flown through
    :func:`~skymason.mission.launch.launch` as a MAVLink mission is; ``stop_after_s`` sets the
    stop event (SIGINT/SIGTERM) that many seconds after the start-up began; ``corrupt`` spoils
    the journal of a killed mission before it is resumed (``bytes``, ``truncate``,
    ``unknown_brick``, ``unknown_uav``, ``twice``, ``readonly``): the resume must refuse it in one
    line, and then goes on from the intact journal (a backup)."""

    index: int
    cfg: MissionConfig
    kill_at_event: int | None = None
    startup: tuple[StartUp, ...] | None = None
    stop_after_s: float | None = None
    corrupt: str | None = None

    def describe(self) -> str:
        c = self.cfg
        faults = " ".join([f"--crash {x.uav}@{x.at_s:g}" for x in c.crashes]
                          + [f"--outage {o.uav}@{o.at_s:g}:{o.duration_s:g}" for o in c.outages])
        lt = "0" if c.link_timeout_s is None else f"{c.link_timeout_s:g}"
        kill = f" (killed at event {self.kill_at_event}, resumed)" if self.kill_at_event is not None else ""
        if self.corrupt is not None:
            kill += f" (journal spoilt before the resume: {self.corrupt})"
        if self.startup is not None:
            ups = ", ".join(f"{k}: ready {u.ready_s:g} s{' never' if u.never_answers else ''}, take-off {u.takeoff_s:g} s"
                            f"{' refused' if u.takeoff_refused else ''}" for k, u in enumerate(self.startup, start=1))
            kill += f" (start-up faults via launch(): {ups})"
        if self.stop_after_s is not None:
            kill += f" (SIGINT {self.stop_after_s:g} s after start-up began)"
        dc = "" if c.deconflict else " --no-deconflict"
        return (f"skymason run --strategy {c.strategy} --structure {c.structure} --uavs {c.uavs} "
                f"--fail-prob {c.fail_prob:g} --seed {c.seed} --link-timeout {lt}{dc} {faults}".rstrip() + kill)


def scenario(seed: int, k: int) -> Scenario:
    """Scenario ``k`` of campaign ``seed`` (module docstring)."""
    rng = random.Random(f"{seed}/faults/{k}")
    if rng.random() < 0.4:
        structure = rng.choice(STRUCTURES)
    else:
        structure = (f"gen:segments={rng.randint(1, 3)},layers={rng.randint(1, 4)},"
                     f"length={rng.choice([1.8, 2.4, 3.0, 4.2])},seed={rng.randint(0, 999)}")
    uavs = rng.randint(2, 10) if rng.random() < 0.9 else 1
    p = rng.choice([0.0, 0.1, 0.25, 0.25, 0.5, 0.75, 0.9])
    crashes = tuple(CrashSpec(u, round(rng.uniform(0.0, 400.0), 1)) for u in range(1, uavs + 1) if rng.random() < 0.2)
    crashed = {c.uav for c in crashes}
    outages = tuple(OutageSpec(u, round(rng.uniform(0.0, 300.0), 1), round(rng.choice([2.0, 10.0, 60.0, 200.0]), 1))
                    for u in range(1, uavs + 1) if u not in crashed and rng.random() < 0.2)
    cfg = MissionConfig(
        structure=structure, uavs=uavs, strategy=rng.choice(["centralized", "decentralized"]), fail_prob=p,
        seed=rng.randint(0, 10**6), crashes=crashes, outages=outages,
        link_timeout_s=None if rng.random() < 0.2 else 3.0,
    )
    kill = rng.randint(3, 200) if rng.random() < 0.25 else None
    cfg = replace(cfg, deconflict=rng.random() >= 0.25)
    # (drawn after the rest, so that the scenarios above stay what they were)
    if outages and rng.random() < 0.3:  # a second outage of one UAV that overlaps its first
        o = rng.choice(outages)
        start = round(o.at_s + rng.uniform(0.1, 0.95) * o.duration_s, 1)
        outages = outages + (OutageSpec(o.uav, start, round(rng.choice([10.0, 60.0, 200.0]), 1)),)
        cfg = replace(cfg, outages=outages)
    startup = stop = corrupt = None
    if rng.random() < 0.15:  # a start-up of their own, maybe failing, maybe stopped
        startup = tuple(StartUp(ready_s=round(rng.uniform(0.0, 20.0), 1), never_answers=rng.random() < 0.05,
                                takeoff_s=round(rng.uniform(2.0, 15.0), 1), takeoff_refused=rng.random() < 0.05)
                        for _ in range(uavs))
        kill = None
    if rng.random() < 0.1:  # SIGINT/SIGTERM: during start-up, or early in the mission
        stop = round(rng.uniform(0.0, 60.0), 1)
        kill = None
    if kill is not None and rng.random() < 0.3:
        corrupt = rng.choice(CORRUPTIONS)
    return Scenario(k, cfg, kill, startup, stop, corrupt)


class _Killed(Exception):
    """The simulated process death of a scenario."""


def _fleet(cfg: MissionConfig, prep: Any, clock: Any, placed: dict[int, tuple[int | None, float]], log: Any = None,
           startup: tuple[StartUp, ...] | None = None) -> tuple[SimulatedSite, list[Vehicle]]:
    from skymason.mission.runner import simulated_fleet
    from skymason.vehicles.simulated import Placement

    site, vehicles = simulated_fleet(cfg, prep, clock, log)
    if startup is not None:
        for v, su in zip(vehicles, startup):
            sim = _simulated(v)
            sim.startup, sim.may_be_airborne = su, False
    if cfg.deconflict:  # the site watches the protected volumes (and is the lanes' camera), as run_mission's does
        from skymason.planner.separation import Separation, SeparationMonitor

        site.airspace = SeparationMonitor(Separation(cfg.separation_m, cfg.separation_height_m))
    for b, (u, t) in placed.items():
        site.placed[b] = Placement(b, u or 0, t, False)
    return site, vehicles


def _simulated(v: Any) -> Any:
    """The simulated vehicle inside a deconfliction wrapper."""
    while hasattr(v, "inner"):
        v = v.inner
    return v


async def _left_airborne(vehicles: list[Vehicle]) -> tuple[list[int], list[int]]:
    """The UAVs in the air at the end: those that answer (nothing excuses them), and those
    out of reach (crashed in the air, or silent in an outage: an autopilot's own failsafe is
    theirs)."""
    answering: list[int] = []
    silent: list[int] = []
    for v in vehicles:
        sim = _simulated(v)
        if sim.airborne:  # (the truth, not the link: with --link-timeout 0 a silent one looks alive)
            (silent if sim._silent(sim.clock.now()) else answering).append(sim.uav_id)
    return answering, silent


async def _fly(cfg: MissionConfig, prep: Any, journal: Journal, log: EventLog, resumed: Any, kill_at: int | None,
               sc: Scenario | None = None) -> tuple[MissionResult | None, SimulatedSite, tuple[list[int], list[int]]]:
    """One process's part of the mission: returns (result or None if killed, its site, the
    UAVs left in the air at its end: answering, out of reach). A scenario with a start-up of
    its own, or a stop, flies through :func:`~skymason.mission.launch.launch`."""
    from skymason.mission.launch import MissionSetupError, launch
    from skymason.mission.runner import run_mission
    from skymason.vehicles.clock import Clock

    clock = Clock()
    startup = sc.startup if sc is not None else None
    site, vehicles = _fleet(cfg, prep, clock, resumed.placed if resumed is not None else {}, log, startup)
    stop_after = sc.stop_after_s if sc is not None else None
    if startup is not None or stop_after is not None:
        stop = asyncio.Event()
        if stop_after is not None:
            asyncio.get_running_loop().call_later(stop_after, stop.set)

        async def open_fleet(out: list[Vehicle]) -> None:
            out.extend(vehicles)

        try:
            result, _ = await launch(cfg, prep, clock, log, open_fleet, stop=stop, journal=journal, resumed=resumed)
        except MissionSetupError as exc:
            assert exc.result is not None  # (launch gives its result with every refusal)
            result = exc.result
        return result, site, await _left_airborne(vehicles)
    task = asyncio.current_task()
    count = [0]

    def killer(rec: dict[str, Any]) -> None:
        count[0] += 1
        if kill_at is not None and count[0] >= kill_at and not journal.frozen:
            journal.frozen = True  # the process is dead: nothing more reaches the disk
            assert task is not None
            task.get_loop().call_soon(task.cancel)

    log.listeners.append(killer)
    try:
        result = await run_mission(cfg, vehicles=vehicles, clock=clock, log=log, prepared=prep, journal=journal,
                                   resumed=resumed)
    except asyncio.CancelledError:
        if journal.frozen:
            return None, site, ([], [])  # (the process died: whoever is up is the next one's)
        raise
    finally:
        log.listeners.remove(killer)
    return result, site, await _left_airborne(vehicles)


def run_scenario(sc: Scenario) -> dict[str, Any]:
    """Run one scenario (killed and resumed if it says so) and check it (module docstring)."""
    from skymason.mission.runner import prepare
    from skymason.mission.virtual_time import VirtualTimeLoop

    out: dict[str, Any] = {"index": sc.index, "killed": sc.kill_at_event is not None}
    loop = VirtualTimeLoop()
    try:
        prep = prepare(sc.cfg)
        journal = Journal.in_memory(["run"])
        result, site, up = loop.run_until_complete(_fly(sc.cfg, prep, journal, EventLog(), None, sc.kill_at_event, sc))
        sites = [site]
        if result is None:  # killed: a new process resumes from the journal
            journal.frozen = False
            if sc.corrupt is not None:
                out["journal_refused"] = _spoilt_resume_refused(journal, sc.corrupt, sc.cfg)
            resumed = journal.resumed()
            journal.begin_run()
            loop.close()
            loop = VirtualTimeLoop()
            result, site, up = loop.run_until_complete(_fly(sc.cfg, prep, journal, EventLog(), resumed, None))
            sites.append(site)
        assert result is not None  # (a resumed run is never killed)
        out.update(_check(prep, journal, result, sites))
        out["left_airborne"], out["airborne_out_of_reach"] = up
        out["ended_at_start_up"] = bool(result.extra.get("not_flown"))
        out["stopped"] = result.end_reason.startswith("stopped")
        if out["ended_at_start_up"] or out["stopped"]:  # ended on purpose (a refusal, a signal): not a stall
            out["stall"] = False
    except Exception as exc:  # a crash of our code: reported with where it happened
        out.update(crash=f"{type(exc).__name__}: {exc}", where=traceback.format_exc(limit=-3))
    finally:
        loop.close()
    return out


def _spoilt_resume_refused(journal: Journal, how: str, cfg: MissionConfig) -> bool:
    """Copy the killed mission's journal to a file, spoil it ``how``, and resume it as
    ``skymason run --resume`` does (open, read back, check against the structure): True if
    that was refused with a :class:`~skymason.mission.journal.JournalError` (a one-line
    refusal), False if the spoilt journal was taken. Anything else raised is a crash of our
    code (the caller reports it)."""
    import os
    import sqlite3
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "mission.journal")
        with sqlite3.connect(path) as copy:
            journal._db.backup(copy)
        copy.close()
        if how in ("bytes", "truncate"):
            size = os.path.getsize(path)
            with open(path, "r+b") as f:
                if how == "truncate":
                    f.truncate(size // 3)
                else:
                    rng = random.Random(size)
                    f.seek(0)
                    f.write(bytes(rng.randrange(256) for _ in range(min(size, 4096))))
        elif how in ("unknown_brick", "unknown_uav", "twice"):
            db = sqlite3.connect(path)
            with db:
                recs = [json.loads(r) for (r,) in db.execute("SELECT record FROM events ORDER BY seq")]
                t = max((r["t"] for r in recs), default=0.0)
                placed = [r for r in recs if r["event"] == "place_ok"]
                if how == "unknown_brick":
                    forged = {"t": t, "uav": 1, "event": "place_ok", "brick": 10**6}
                elif how == "unknown_uav":
                    forged = {"t": t, "uav": cfg.uavs + 7, "event": "place_ok", "brick": prep_first_brick(cfg)}
                else:  # a brick placed a second time, by another UAV
                    b = placed[0]["brick"] if placed else prep_first_brick(cfg)
                    forged = {"t": t, "uav": (placed[0]["uav"] % cfg.uavs) + 1 if placed else 1, "event": "place_ok",
                              "brick": b}
                    if not placed:  # nothing to contradict yet: place it twice
                        db.execute("INSERT INTO events (t, uav, event, brick, record) VALUES (?, ?, ?, ?, ?)",
                                   (t, forged["uav"], "place_ok", b, json.dumps(forged)))
                db.execute("INSERT INTO events (t, uav, event, brick, record) VALUES (?, ?, ?, ?, ?)",
                           (t, forged["uav"], "place_ok", forged["brick"], json.dumps(forged)))
            db.close()
        elif how == "readonly":  # (root writes through modes: then this is one more intact journal)
            os.chmod(path, 0o444)
            os.chmod(d, 0o555)
            if os.geteuid() == 0:
                os.chmod(d, 0o755)
                return True
        try:
            spoilt = Journal.open(path)
            try:
                _resume_checked(spoilt, cfg)
            finally:
                spoilt.close()
        except JournalError:
            return True
        finally:
            os.chmod(d, 0o755)
        return False


def prep_first_brick(cfg: MissionConfig) -> int:
    """The id of the structure's first brick (a real one, for a forged record)."""
    from skymason.mission.runner import prepare

    return prepare(cfg).structure.bricks[0].id


def _resume_checked(journal: Journal, cfg: MissionConfig) -> Any:
    """What ``--resume`` does with a journal: read the mission back, checked against the
    structure and the UAVs, and take it over."""
    from skymason.mission.runner import prepare

    resumed = journal.resumed(prepare(cfg).graph, cfg.uavs)
    journal.begin_run()
    return resumed


def _check(prep: Any, journal: Journal, result: Any, sites: list[SimulatedSite]) -> dict[str, Any]:
    recs = journal.records()
    order = [r["brick"] for r in recs if r["event"] == "place_ok"]
    violations = []
    dup = [b for b, n in Counter(order).items() if n > 1]
    if dup:
        violations.append(f"bricks placed twice: {sorted(dup)[:5]}")
    premature = sum(p.premature for s in sites for p in s.placed.values())
    if premature or not prep.graph.is_order_valid(list(dict.fromkeys(order))):
        violations.append(f"a brick placed before its dependencies ({premature} on the wall)")
    on_wall = set(sites[-1].placed)
    journaled = {r["brick"] for r in recs if r["event"] in ("place_ok", "found_placed")}
    if journaled != on_wall:
        violations.append(f"journal and wall differ: journal only {sorted(journaled - on_wall)[:5]}, "
                          f"wall only {sorted(on_wall - journaled)[:5]}")
    monitors = [s.airspace for s in sites if s.airspace is not None]
    end = max((r["t"] for r in recs), default=0.0)
    for m in monitors:
        m.close(end)
    losses = [loss for m in monitors for loss in m.losses]
    if losses:
        closest = min(loss.distance_m for loss in losses)
        violations.append(f"{len(losses)} separation losses though deconflicted (closest {closest:.2f} m, "
                          f"UAVs {losses[0].a} and {losses[0].b} at {losses[0].start_s:.1f} s)")
    survivors = [u.uav for u in result.per_uav if not u.lost]
    return {"complete": result.complete, "survivor": bool(survivors), "violations": violations,
            "end_reason": result.end_reason, "hang": result.end_reason.startswith("time limit"),
            "stall": bool(survivors) and not result.complete}


def _overlapping(cfg: MissionConfig) -> bool:
    """Two outages of one UAV overlap."""
    by = sorted((o.uav, o.at_s, o.at_s + o.duration_s) for o in cfg.outages)
    return any(a[0] == b[0] and b[1] < a[2] for a, b in zip(by, by[1:]))


def _run_chunk(scs: list[Scenario]) -> list[dict[str, Any]]:
    return [run_scenario(s) for s in scs]


def _mock_scenario(seed: int, k: int) -> tuple[Scenario, float]:
    rng = random.Random(f"{seed}/faults/mock/{k}")
    uavs = rng.randint(1, 3)
    crashes = tuple(CrashSpec(u, round(rng.uniform(5.0, 120.0), 1)) for u in range(2, uavs + 1) if rng.random() < 0.3)
    cfg = MissionConfig(structure=rng.choice(["icuas2020", "gen:segments=1,layers=2,length=2.4,seed=1"]), uavs=uavs,
                        strategy=rng.choice(["centralized", "decentralized"]), fail_prob=rng.choice([0.0, 0.25, 0.5]),
                        seed=rng.randint(0, 10**6), crashes=crashes, max_mission_s=2400.0)
    kill = rng.randint(10, 60) if rng.random() < 0.3 else None
    loss = rng.choice([0.0, 5.0, 15.0, 30.0])
    stop = round(rng.uniform(0.0, 4.0), 2) if kill is None and rng.random() < 0.25 else None  # SIGINT (wall s) early on
    return Scenario(-k - 1, cfg, kill, stop_after_s=stop), loss


async def _fly_mock(sc: Scenario, packet_loss_pct: float, speedup: float = 20.0,
                    ) -> tuple[Any, Any, Journal, list[int]]:
    """The scenario over MAVLink on an in-process mock fleet; a kill cancels the mission (its
    journal frozen at that event) and a second mission resumes it on the same, still flying, fleet."""
    from skymason.mission.mavlink_backend import fly, mock_faults, mock_fleet_for
    from skymason.mission.runner import prepare

    cfg = sc.cfg
    journal = Journal.in_memory(["run"])
    async with mock_fleet_for(cfg, prepare(cfg), speedup=speedup, packet_loss_pct=packet_loss_pct) as fleet:
        site = fleet.site
        faults = mock_faults(cfg, fleet)
        flat = replace(cfg, crashes=(), outages=())
        log = EventLog()
        count = [0]
        task = asyncio.current_task()

        def killer(rec: dict[str, Any]) -> None:
            count[0] += 1
            if sc.kill_at_event is not None and count[0] >= sc.kill_at_event and not journal.frozen:
                journal.frozen = True
                assert task is not None  # (this coroutine runs in a task)
                task.get_loop().call_soon(stop.set)

        stop = asyncio.Event()
        if sc.stop_after_s is not None:  # SIGINT this many wall seconds in: during start-up, or just after
            asyncio.get_running_loop().call_later(sc.stop_after_s, stop.set)
        log.listeners.append(killer)
        result = await fly(flat, fleet.connection_strings, speedup=speedup, log=log, on_start=faults,
                           origin=fleet.site_origin, journal=journal, stop=stop)
        if journal.frozen:  # the mission process died here; a new one takes over
            journal.frozen = False
            resumed = journal.resumed()
            journal.begin_run()
            result = await fly(flat, fleet.connection_strings, speedup=speedup, log=EventLog(), origin=fleet.site_origin,
                               journal=journal, resumed=resumed)
        return result, site, journal, await _mock_left_up(fleet, cfg.uavs)


async def _mock_left_up(fleet: Any, n: int, within_s: float = 120.0) -> list[int]:
    """The mock's vehicles still in the air, armed and not crashed, ``within_s`` sim seconds
    after the mission ended (those sent home have landed by then)."""
    def up() -> list[int]:
        out = []
        for k in range(1, n + 1):
            v = fleet.vehicle(k)
            if not v.crashed and not v.kin.on_ground:
                out.append(k)
        return out

    end = fleet.now_s() + within_s
    while up() and fleet.now_s() < end:
        await fleet.sleep_sim(2.0)
    return up()


def run_mock_scenario(sc: Scenario, packet_loss_pct: float) -> dict[str, Any]:
    """A scenario over MAVLink against the mock (in-process, loopback UDP, 20x), killed and
    resumed if it says so; its invariants checked against the mock's own wall."""
    out: dict[str, Any] = {"index": sc.index, "killed": sc.kill_at_event is not None, "mock": True,
                           "packet_loss_pct": packet_loss_pct}
    try:
        result, site, journal, left_up = asyncio.run(_fly_mock(sc, packet_loss_pct))
        recs = journal.records()
        order = [r["brick"] for r in recs if r["event"] == "place_ok"]
        violations = [f"bricks placed twice: {sorted(b for b, n in Counter(order).items() if n > 1)[:5]}"] \
            if len(set(order)) != len(order) else []
        on_wall = site.placed_brick_ids()
        if not set(order) <= on_wall:
            violations.append(f"placements the mock's wall does not hold: {sorted(set(order) - on_wall)[:5]}")
        survivors = [u.uav for u in result.per_uav if not u.lost]
        ended = bool(result.extra.get("not_flown")) or result.end_reason.startswith("stopped")
        out.update(complete=result.complete, survivor=bool(survivors), violations=violations,
                   end_reason=result.end_reason, hang=result.end_reason.startswith("time limit"),
                   stall=bool(survivors) and not result.complete and not ended, left_airborne=left_up,
                   airborne_out_of_reach=[], ended_at_start_up=bool(result.extra.get("not_flown")),
                   stopped=result.end_reason.startswith("stopped"))
    except Exception as exc:
        out.update(crash=f"{type(exc).__name__}: {exc}", where=traceback.format_exc(limit=-3))
    return out


def run_campaign(runs: int, *, seed: int = 0, jobs: int | None = None, mock: int = 0,
                 progress: bool = False) -> dict[str, Any]:
    """Run ``runs`` simulated scenarios (and ``mock`` MAVLink ones) and tally them."""
    from skymason.mission.experiments import ExperimentPool

    scs = [scenario(seed, k) for k in range(runs)]
    chunk = 20
    chunks = [scs[i:i + chunk] for i in range(0, len(scs), chunk)]
    results: list[dict[str, Any]] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=runs + mock, desc="fault scenarios", unit="mission", leave=False)
    try:
        with ExperimentPool(jobs) as pool:
            for c, res in zip(chunks, pool.map(_run_chunk, chunks)):
                results.extend(res)
                if bar:
                    bar.update(len(c))
        for k in range(mock):
            sc, loss = _mock_scenario(seed, k)
            results.append(run_mock_scenario(sc, loss))
            if bar:
                bar.update(1)
    finally:
        if bar:
            bar.close()
    by_index = {s.index: s for s in scs}
    by_index.update({_mock_scenario(seed, k)[0].index: _mock_scenario(seed, k)[0] for k in range(mock)})
    crashed = [r for r in results if "crash" in r]
    ok = [r for r in results if "crash" not in r]
    # a mission refused at start-up, or stopped by a signal, ended as it should: it is judged
    # on the air it left (nobody), not on its wall
    flown = [r for r in ok if not r.get("ended_at_start_up") and not r.get("stopped")]
    with_survivor = [r for r in flown if r["survivor"]]
    tally = {
        "seed": seed, "scenarios": len(results), "simulated": runs, "mock": mock,
        "killed_and_resumed": sum(r["killed"] for r in results),
        "completed": sum(r["complete"] for r in ok),
        "with_a_survivor": len(with_survivor),
        "completed_given_a_survivor": sum(r["complete"] for r in with_survivor),
        "violations": sum(bool(r["violations"]) for r in ok),
        "stalls": sum(r["stall"] for r in ok),
        "hangs": sum(r.get("hang", False) for r in ok),
        "deconflicted": sum(s.cfg.deconflict for s in scs),
        "startup_scenarios": sum(s.startup is not None for s in scs),
        "ended_at_start_up": sum(bool(r.get("ended_at_start_up")) for r in ok),
        "stopped_by_signal": sum(bool(r.get("stopped")) for r in ok),
        "overlapping_outages": sum(_overlapping(s.cfg) for s in scs),
        "left_airborne": sum(len(r.get("left_airborne", ())) for r in ok),
        "airborne_out_of_reach": sum(len(r.get("airborne_out_of_reach", ())) for r in ok),
        "journal_vs_site": sum(any(v.startswith("journal and wall differ") or v.startswith("placements the mock")
                                   for v in r["violations"]) for r in ok),
        "spoilt_journals": sum("journal_refused" in r for r in ok),
        "spoilt_journals_taken": sum(r.get("journal_refused") is False for r in ok),
        "crashes_of_our_code": len(crashed),
        "examples": [],
    }
    worst_first = ([r for r in ok if r["violations"]] + [r for r in ok if r.get("left_airborne")]
                   + [r for r in ok if r.get("journal_refused") is False]
                   + [r for r in ok if not r["violations"] and (r["stall"] or r.get("hang"))])
    for r in worst_first[:5] + crashed[:5]:  # violations first: they matter most
        what = (r.get("crash") or "; ".join(r["violations"])
                or (f"left in the air (answering): UAV {r['left_airborne']}" if r.get("left_airborne") else "")
                or ("a spoilt journal was resumed" if r.get("journal_refused") is False else "")
                or f"stall: {r['end_reason']}")
        tally["examples"].append({"scenario": r["index"], "what": what, "repro": by_index[r["index"]].describe(),
                                  **({"where": r["where"]} if "where" in r else {})})
    return tally


def format_campaign(t: dict[str, Any]) -> str:
    def pct(a: float, b: float) -> str:
        return f"{100.0 * a / b:.2f} %" if b else "-"

    lines = [
        f"skymason faults: seed {t['seed']}, {t['scenarios']} scenarios ({t['simulated']} simulated, {t['mock']} on the "
        f"mock over MAVLink; {t['killed_and_resumed']} killed and resumed from their journal; "
        f"{t.get('deconflicted', 0)} of the simulated ones deconflicted)",
        f"  completed                    {t['completed']:>7}  ({pct(t['completed'], t['scenarios'])})",
        f"  completed given a survivor   {t['completed_given_a_survivor']:>7} of {t['with_a_survivor']}  "
        f"({pct(t['completed_given_a_survivor'], t['with_a_survivor'])})",
        f"  violations                   {t['violations']:>7}",
        f"  stalls                       {t['stalls']:>7}",
        f"  hangs (time limit reached)   {t.get('hangs', 0):>7}",
        f"  left in the air, answering   {t.get('left_airborne', 0):>7}   (UAVs; out of reach, crashed or silent: "
        f"{t.get('airborne_out_of_reach', 0)})",
        f"  journal != site              {t.get('journal_vs_site', 0):>7}",
        f"  spoilt journals resumed      {t.get('spoilt_journals_taken', 0):>7} of {t.get('spoilt_journals', 0)}  "
        "(each must be refused in one line)",
        f"  ended at start-up / stopped  {t.get('ended_at_start_up', 0):>7} / {t.get('stopped_by_signal', 0)}   "
        f"(of {t.get('startup_scenarios', 0)} with start-up faults; {t.get('overlapping_outages', 0)} with "
        "overlapping outages)",
        f"  crashes of our code          {t['crashes_of_our_code']:>7}   (tracebacks)",
    ]
    for e in t["examples"]:
        lines.append(f"  scenario {e['scenario']}: {e['what']}\n    {e['repro']}")
    return "\n".join(lines)

