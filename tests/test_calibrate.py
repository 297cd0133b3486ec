"""Durations learned from flying (issue 21 item 4): the fit, the profile file, ``calibrate``
against the mock, and ``run --profile``."""

from __future__ import annotations

import asyncio
import json
import math
import random
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from skymason.mission.calibrate import Leg, Measurements, Pattern, calibrate, fit
from skymason.mission.cli import main
from skymason.mission.config import MissionConfig
from skymason.mission.duration_profile import FORMAT, DurationProfile, ProfileError, load_profile
from skymason.mission.prepared import prepare
from skymason.mission.runner import simulate
from skymason.planner.flight_model import AxisModel, FlightModel, fit_axis
from skymason.planner.geometry import Ned
from tests.helpers import G, mission_fleet, wall

TRUTH = FlightModel(AxisModel(4.0, 1 / 2.0, 0.35, 0.9), AxisModel(1.5, 1 / 1.2, 0.2, 0.6))


def synthetic_flight(model: FlightModel, noise_s: float, seed: int = 0) -> Measurements:
    """The calibration pattern's legs as ``model`` flies them, with Gaussian timing noise."""
    rng = random.Random(seed)
    m = Measurements()
    p = Pattern()
    for _ in range(p.repeats):
        for d in p.horizontal_m:
            m.legs += [Leg("h", d, False, model.leg_s(d, 0) + rng.gauss(0, noise_s)) for _ in range(2)]
        for d in p.vertical_m:
            m.legs += [Leg("v", d, False, model.leg_s(0, d) + rng.gauss(0, noise_s)) for _ in range(2)]
        for d in (1.8, 1.0):
            m.legs.append(Leg("v", d, True, model.leg_s(0, d, precise=True) + rng.gauss(0, noise_s)))
        for d in p.precise_horizontal_m:
            m.legs.append(Leg("h", d, True, model.leg_s(d, 0, precise=True) + rng.gauss(0, noise_s)))
    m.grab_s = [0.3 + rng.gauss(0, noise_s) for _ in range(3)]
    m.release_s = [0.2 + rng.gauss(0, noise_s) for _ in range(3)]
    m.hold_s = [0.1] * 3
    return m


# -- the fit (pure) --------------------------------------------------------------------------------
def test_the_fit_recovers_known_parameters_from_a_synthetic_flight():
    prof = fit(synthetic_flight(TRUTH, 0.0))
    h, v = prof.flight.horizontal, prof.flight.vertical
    assert h.speed_m_s == pytest.approx(4.0, rel=0.01) and h.accel_m_s2 == pytest.approx(2.0, rel=0.02)
    assert v.speed_m_s == pytest.approx(1.5, rel=0.01) and v.accel_m_s2 == pytest.approx(1.2, rel=0.02)
    assert h.settle_s == pytest.approx(0.35, abs=0.01) and v.settle_s == pytest.approx(0.2, abs=0.01)
    assert h.precise_settle_s == pytest.approx(0.9, abs=0.01) and v.precise_settle_s == pytest.approx(0.6, abs=0.01)
    assert prof.grab_s == pytest.approx(0.3) and prof.release_s == pytest.approx(0.2)
    assert prof.residuals["horizontal_rms_s"] < 1e-3 and prof.residuals["vertical_rms_s"] < 1e-3
    # the pick attempt as the vehicle flies it: precise descent, grab, climb
    assert prof.pick_s == pytest.approx(TRUTH.leg_s(0, 1.8, True) + 0.3 + TRUTH.leg_s(0, 1.8), abs=0.02)


def test_with_noise_the_fit_predicts_legs_and_reports_its_residuals():
    prof = fit(synthetic_flight(TRUTH, 0.05, seed=3))
    assert 0.02 < prof.residuals["horizontal_rms_s"] < 0.1  # the noise shows in the residuals
    for d in (1.5, 3.0, 6.0, 10.0):  # legs of the mission's lengths, predicted within 0.15 s
        assert prof.flight.leg_s(d, 0) == pytest.approx(TRUTH.leg_s(d, 0), abs=0.15)
        assert prof.flight.leg_s(0, d / 4) == pytest.approx(TRUTH.leg_s(0, d / 4), abs=0.15)


def test_an_instantaneous_axis_is_fitted_as_one():
    f = fit_axis([1, 2, 4, 8], [x / 2.0 - 0.25 for x in (1, 2, 4, 8)])
    assert f.axis.inv_accel_s2_m == 0 and f.axis.speed_m_s == pytest.approx(2.0, rel=1e-3)
    assert f.axis.settle_s == pytest.approx(-0.25, abs=1e-3)


def test_a_fit_needs_two_lengths():
    with pytest.raises(ValueError, match="two different lengths"):
        fit_axis([2.0, 2.0], [1.0, 1.1])


def test_the_flight_model_times_the_slower_axis_and_the_planner_believes_it():
    f = FlightModel(AxisModel(2.0), AxisModel(1.0))
    assert f.between_s(Ned(0, 0, -3), Ned(4, 0, -2)) == pytest.approx(2.0)
    assert f.between_s(Ned(0, 0, -3), Ned(1, 0, 0)) == pytest.approx(3.0)  # the climb is slower


# -- the file ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_a_profile_round_trips(tmp_path, suffix):
    prof = fit(synthetic_flight(TRUTH, 0.02), measured_on={"url": "udpin:127.0.0.1:1", "autopilot": "px4"})
    back = load_profile(prof.save(tmp_path / f"p{suffix}"))
    for a, b in ((back.flight.horizontal, prof.flight.horizontal), (back.flight.vertical, prof.flight.vertical)):
        assert (a.speed_m_s, a.settle_s, a.precise_settle_s) == (b.speed_m_s, b.settle_s, b.precise_settle_s)
        assert a.inv_accel_s2_m == pytest.approx(b.inv_accel_s2_m, rel=1e-12)  # stored as an acceleration
    assert (back.grab_s, back.release_s, back.hold_s, back.takeoff_s) == (prof.grab_s, prof.release_s, prof.hold_s,
                                                                          prof.takeoff_s)
    assert back.pick_s == pytest.approx(prof.pick_s, rel=1e-12) and back.measured_on["autopilot"] == "px4"
    if suffix == ".json":
        doc = json.loads((tmp_path / "p.json").read_text())
        assert doc["format"] == FORMAT and doc["version"] == 1 and "speed_m_s" in doc["horizontal"]


def _good(tmp_path) -> dict:
    return fit(synthetic_flight(TRUTH, 0.0)).to_json()


def _with(doc: dict, path: tuple, value: object) -> dict:
    d = json.loads(json.dumps(doc))
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return d


@pytest.mark.parametrize("content", [
    b"", b"not json", b"[1, 2]", b"\xff\xfe\x00garbage", b'{"format": "skymason-duration-profile"}',
    b'{"a": ' * 5000 + b"1" + b"}" * 5000, b" " * (300 * 1024),
])
def test_bad_profile_files_are_refused_in_one_line(tmp_path, content):
    p = tmp_path / "bad.json"
    p.write_bytes(content)
    with pytest.raises(ProfileError) as e:
        load_profile(p)
    assert "\n" not in str(e.value) and "--profile" in str(e.value)


@pytest.mark.parametrize("path,value", [
    (("version",), 2), (("version",), True), (("format",), "other"), (("horizontal",), [1]),
    (("horizontal", "speed_m_s"), -1), (("horizontal", "speed_m_s"), "fast"), (("vertical", "accel_m_s2"), 0),
    (("vertical", "settle_s"), 1e9), (("gripper", "grab_s"), None), (("heights", "pick_descent_m"), -2),
    (("hold_s",), "x"), (("measured_on",), 3),
])
def test_profiles_with_bad_values_are_refused_in_one_line(tmp_path, path, value):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(_with(_good(tmp_path), path, value)))
    with pytest.raises(ProfileError) as e:
        load_profile(p)
    assert "\n" not in str(e.value)


def test_nan_and_a_directory_are_refused(tmp_path):
    p = tmp_path / "nan.json"
    p.write_text(re.sub(r'"speed_m_s": [0-9.e+-]+', '"speed_m_s": NaN', json.dumps(_good(tmp_path)), count=1))
    with pytest.raises(ProfileError, match="speed_m_s"):
        load_profile(p)
    with pytest.raises(ProfileError, match="directory"):
        load_profile(tmp_path)


def test_run_with_a_bad_profile_says_one_line_and_exits_2(tmp_path, capsys):
    p = tmp_path / "bad.json"
    p.write_text('{"format": "skymason-duration-profile", "version": 99}')
    assert main(["run", "--profile", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "version 99" in err and "Traceback" not in err


# -- run --profile ---------------------------------------------------------------------------------
def test_run_profile_changes_the_planners_beliefs_and_the_simulators_durations(tmp_path, capsys):
    slow = FlightModel(AxisModel(1.0, 1.0, 0.5, 1.0), AxisModel(0.5, 1.0, 0.5, 1.0))
    prof = DurationProfile(slow, 0.5, 0.5, hold_s=0.1)
    path = prof.save(tmp_path / "slow.json")
    cfg = MissionConfig(uavs=1, fail_prob=0.0)
    mine = prof.apply(cfg)
    model = prepare(mine).model
    assert model.flight == slow and model.pick_s == pytest.approx(prof.pick_s) and model.cruise_speed_m_s == 1.0
    s = prepare(mine).structure
    b = s.bricks[0]
    assert model.task_s(s, b) > 1.5 * prepare(cfg).model.task_s(s, b)  # the completion belief of a task

    def run(*extra: str) -> dict:
        assert main(["run", "--uavs", "1", "--fail-prob", "0", "--json", *extra]) == 0
        return json.loads(capsys.readouterr().out)

    default, profiled = run(), run("--profile", str(path))
    assert profiled["makespan_s"] > 1.5 * default["makespan_s"]
    assert profiled["expected_lower_bound_s"] > default["expected_lower_bound_s"]
    assert profiled["makespan_s"] == pytest.approx(simulate(mine).makespan_s)


# -- the communication-less lanes with a measured flight model -------------------------------------
SITL_PROFILE = Path(__file__).resolve().parent.parent / "bench" / "profiles" / "arducopter-sitl-x5.json"


@pytest.mark.parametrize("fail_prob", [0.0, 0.25])
def test_the_communication_less_simulation_with_the_sitl_profile_completes(fail_prob):
    """ArduCopter SITL's vertical axis (1.5 m/s, 0.9 m/s²) takes 0.93 s down the half metre to the
    flag point: more than the three quarters of the simulator's 1 s slot a UAV has to get there,
    so no UAV ever went in and the mission stalled with nothing placed. The slot is made long
    enough for the vehicles' own descent."""
    cfg = load_profile(SITL_PROFILE).apply(MissionConfig(structure="icuas2020", uavs=3, fail_prob=fail_prob,
                                                         strategy="decentralized", seed=0))
    r = simulate(cfg)
    assert r.complete and r.end_reason == "complete", r.end_reason
    assert r.separation_losses == 0 and r.summary()["premature_placements"] == 0
    assert 400.0 < r.makespan_s < 800.0  # flown on SITL: 550.8 s


def test_the_lanes_slot_leaves_half_of_it_for_the_descent_to_the_flag_point():
    from skymason.mission.runner import SIMULATED_SLOT_S, deconfliction_plan, flag_descent_s, simulated_margin_m
    from skymason.planner.lanes import FLAG_M

    sitl = load_profile(SITL_PROFILE).apply(MissionConfig(structure=SHORT, uavs=2, strategy="decentralized"))
    plain = MissionConfig(structure=SHORT, uavs=2, strategy="decentralized")
    for cfg, slot in ((plain, SIMULATED_SLOT_S), (sitl, 2.0)):
        plan = deconfliction_plan(cfg, prepare(cfg), 2, simulated_margin_m(cfg), SIMULATED_SLOT_S)
        assert plan.slot_s == slot  # the defaults' 1 s kept; longer only when it must be
        late = plan.slot_s / 4 + flag_descent_s(cfg)  # decided as late as a UAV may, there when the model says
        assert plan.decided_in_time(1, 0.0, late)
    assert flag_descent_s(sitl) == pytest.approx(sitl.flight_model.leg_s(0.0, FLAG_M))
    assert flag_descent_s(sitl) > 0.75  # too long for the 1 s slot


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(0.3, 3.0), st.floats(0.0, 3.0), st.floats(-0.5, 1.0), st.floats(0.5, 6.0), st.floats(0.0, 1.0),
       st.floats(0.0, 0.25))
def test_the_communication_less_simulation_completes_whatever_the_flight_model(v_speed, v_inv_accel, v_settle,
                                                                              h_speed, h_inv_accel, fail_prob):
    """Whatever the vehicles' accelerations, speeds and settling, the lanes' turns let them in."""
    flight = FlightModel(AxisModel(h_speed, h_inv_accel, 0.1, 0.3), AxisModel(v_speed, v_inv_accel, v_settle, v_settle))
    cfg = DurationProfile(flight, 2.0, 2.0, hold_s=0.5).apply(
        MissionConfig(structure=SHORT, uavs=2, fail_prob=fail_prob, strategy="decentralized", seed=1))
    r = simulate(cfg)
    assert r.complete, (r.end_reason, flight)
    assert r.separation_losses == 0


# -- calibrate against the mock --------------------------------------------------------------------
SPEEDUP = 20.0
SHORT = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G])])
TOLERANCE = 0.08
"""The calibrated simulator's makespan of a short mission on the mock, relative: the mock's
position telemetry at 20x arrives every 0.4 s of mission time, and both the calibration and
the mission see it (icuas2020: within 3 %, bench/calibration.py)."""


@pytest.mark.asyncio
async def test_calibrate_on_the_mock_predicts_a_short_mission(tmp_path):
    from skymason.mission.mavlink_backend import fly
    from skymason.mock_autopilot.fleet import MockFleet
    from skymason.vehicles.geo import GeoOrigin

    async with MockFleet(n=1, speedup=SPEEDUP) as one:
        prof, m = await calibrate(one.connection_strings[0], speedup=SPEEDUP, origin=GeoOrigin(*one.configs[0].home),
                                  pattern=Pattern(repeats=1))
    h, v = prof.flight.horizontal, prof.flight.vertical
    assert h.speed_m_s == pytest.approx(2.0, rel=0.15) and v.speed_m_s == pytest.approx(1.0, rel=0.3)  # the mock's
    assert prof.residuals["horizontal_rms_s"] < 0.5 and len(m.legs) >= 24 and m.takeoff_s is not None
    assert prof.measured_on["autopilot"] == "px4" and prof.measured_on["speedup"] == SPEEDUP
    load_profile(prof.save(tmp_path / "mock.json"))

    cfg = prof.apply(MissionConfig(structure=SHORT, uavs=1, fail_prob=0.0))
    predicted = (await asyncio.to_thread(simulate, cfg)).makespan_s  # its own virtual-time loop
    async with mission_fleet(cfg, speedup=SPEEDUP) as fleet:
        r = await fly(cfg, fleet.connection_strings, speedup=SPEEDUP, origin=GeoOrigin(*fleet.configs[0].home))
    assert r.complete and predicted is not None and r.makespan_s is not None
    assert abs(predicted - r.makespan_s) / r.makespan_s < TOLERANCE, (predicted, r.makespan_s)
    assert not math.isnan(prof.pick_s)


def test_the_calibrate_command_writes_a_profile_that_run_takes(tmp_path, capsys):
    """``skymason calibrate`` against a mock autopilot (served from a thread of its own), then
    ``skymason run --profile`` on what it wrote."""
    import threading

    from skymason.mock_autopilot.fleet import MockFleet

    ready, box = threading.Event(), {}

    def serve() -> None:
        async def go() -> None:
            async with MockFleet(n=1, speedup=SPEEDUP) as f:
                box.update(url=f.connection_strings[0], home=f.configs[0].home, stop=asyncio.Event(),
                           loop=asyncio.get_running_loop())
                ready.set()
                await box["stop"].wait()

        asyncio.run(go())

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    assert ready.wait(30)
    out = tmp_path / "mock.json"
    h = box["home"]
    try:
        rc = main(["calibrate", "--connect", box["url"], "--speedup", str(SPEEDUP), "--repeats", "1",
                   "--origin", f"{h.lat_deg},{h.lon_deg},{h.alt_m}", "--out", str(out)])
    finally:
        box["loop"].call_soon_threadsafe(box["stop"].set)
        t.join(30)
    text = capsys.readouterr().out
    assert rc == 0 and "horizontal" in text and "residuals rms" in text and str(out) in text
    assert load_profile(out).flight.horizontal.speed_m_s == pytest.approx(2.0, rel=0.15)
    assert main(["run", "--uavs", "1", "--fail-prob", "0", "--json", "--profile", str(out)]) == 0


@pytest.mark.parametrize("argv,says", [
    (["--uav", "0"], "--uav"), (["--repeats", "0"], "--repeats"), (["--speedup", "-1"], "--speedup"),
    (["--out", ""], "--out"), (["--origin", "nowhere"], "--origin"),
])
def test_calibrate_refuses_bad_options_in_one_line(capsys, argv, says):
    assert main(["calibrate", "--connect", "udpin:127.0.0.1:9", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and "Traceback" not in err
