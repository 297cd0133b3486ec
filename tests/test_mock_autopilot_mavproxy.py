"""MAVProxy (a third-party GCS, installed by pip) detects a mock vehicle and reads its parameters."""

from __future__ import annotations

import asyncio
import os
import re
import shutil
import sys

import pytest



def _mavproxy() -> str | None:
    exe = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
    return exe if os.path.exists(exe) else shutil.which("mavproxy.py")


@pytest.mark.asyncio
@pytest.mark.parametrize("autopilot, param, value", [("px4", "MIS_TAKEOFF_ALT", "2.5"), ("ardupilot", "WPNAV_SPEED", "200")])
async def test_mavproxy_detects_vehicle_and_reads_params(mock_fleet, tmp_path, autopilot, param, value):
    exe = _mavproxy()
    # MAVProxy is a test dependency (pyproject's test extra): a missing one is a broken set-up, not a skip
    assert exe is not None, "MAVProxy is not installed: pip install -e '.[test]'"
    fleet = await mock_fleet(1, autopilot=autopilot, speedup=5)
    env = dict(os.environ, HOME=str(tmp_path), PYTHONUNBUFFERED="1")
    proc = await asyncio.create_subprocess_exec(
        sys.executable, exe, f"--master={fleet.connection_strings[0]}", "--default-modules=param,cmdlong,mode,arm,wp",
        f"--state-basedir={tmp_path}", stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT, env=env, cwd=str(tmp_path),
    )
    lines: list[str] = []

    async def expect(pattern: str, timeout: float) -> re.Match:
        rx = re.compile(pattern)
        for line in lines:
            if (m := rx.search(line)):
                return m
        async def read():
            while True:
                raw = await proc.stdout.readline()
                if not raw:
                    raise AssertionError(f"MAVProxy exited before printing {pattern!r}:\n" + "".join(lines))
                lines.append(raw.decode(errors="replace"))
                if (m := rx.search(lines[-1])):
                    return m
        try:
            return await asyncio.wait_for(read(), timeout)
        except TimeoutError:
            raise AssertionError(f"MAVProxy did not print {pattern!r} within {timeout} s:\n" + "".join(lines)) from None

    async def command(text: str) -> None:
        proc.stdin.write(text.encode() + b"\n")
        await proc.stdin.drain()

    try:
        await expect(r"Detected vehicle 1:1", 30)
        n = int((await expect(r"Received (\d+) parameters", 30)).group(1))
        assert n == len(fleet.vehicle(1).params)
        await command(f"param show {param}")
        m = await expect(rf"{param}\s+(\S+)", 15)
        assert float(m.group(1)) == pytest.approx(float(value))
        await command(f"param set {param} 3")
        deadline = asyncio.get_running_loop().time() + 10
        while fleet.vehicle(1).params.get(param) != pytest.approx(3.0):
            assert asyncio.get_running_loop().time() < deadline, "param set did not reach the vehicle:\n" + "".join(lines)
            await asyncio.sleep(0.05)
        # MAVProxy's cache takes the PARAM_VALUE echo (on a busy machine, maybe after the next show)
        deadline = asyncio.get_running_loop().time() + 30
        while True:
            lines.clear()
            await command(f"param show {param}")
            m = await expect(rf"{param}\s+(\S+)\s*$", 15)
            if float(m.group(1)) == pytest.approx(3.0):
                break
            assert asyncio.get_running_loop().time() < deadline, "MAVProxy's cache never took the echo:\n" + "".join(lines)
            await asyncio.sleep(0.5)
        if autopilot == "ardupilot":
            await command("mode GUIDED")
            await expect(r"GUIDED>", 15)
            assert fleet.vehicle(1).mode.name == "GUIDED"
        await command("arm throttle")
        await expect(r"(?i)armed", 15)
        deadline = asyncio.get_running_loop().time() + 5
        while not fleet.vehicle(1).armed:
            assert asyncio.get_running_loop().time() < deadline, "".join(lines)
            await asyncio.sleep(0.05)
    finally:
        if proc.returncode is None:
            proc.kill()
        await asyncio.wait_for(proc.wait(), 10)


@pytest.mark.asyncio
async def test_mavproxy_watches_a_mission_through_the_ground_station_link(tmp_path):
    """Every mock vehicle has a second, ground-station link (like PX4 SITL's to 14550): MAVProxy
    listening there sees every vehicle while skymason flies the mission on the first links,
    and the mission loses nobody."""
    from skymason.mock_autopilot.udp import free_udp_ports
    from skymason.mission.config import MissionConfig
    from skymason.mission.mavlink_backend import fly
    from tests.helpers import mission_fleet

    exe = _mavproxy()
    assert exe is not None, "MAVProxy is not installed: pip install -e '.[test]'"
    [gcs_port] = free_udp_ports(1)
    # 3 bricks take ~38 s on an idle machine: 60 s leaves a busy one room
    cfg = MissionConfig(uavs=2, fail_prob=0.0, max_mission_s=60.0)
    # the default mission (deconflicted): the mock laid out by its plan's pads and spawns
    async with mission_fleet(cfg, speedup=20.0, gcs_port=gcs_port) as fleet:
        env = dict(os.environ, HOME=str(tmp_path), PYTHONUNBUFFERED="1")
        proc = await asyncio.create_subprocess_exec(
            sys.executable, exe, f"--master=udpin:127.0.0.1:{gcs_port}", "--default-modules=cmdlong",
            f"--state-basedir={tmp_path}", stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, env=env, cwd=str(tmp_path),
        )
        lines: list[str] = []

        async def read() -> None:
            while raw := await proc.stdout.readline():
                lines.append(raw.decode(errors="replace"))

        reader = asyncio.ensure_future(read())
        try:
            r = await fly(cfg, fleet.connection_strings, origin=fleet.site_origin, speedup=20.0)
            # the vehicles go on beating on the ground-station link: a MAVProxy still starting
            # on a busy machine (its imports take seconds) sees them late, not never
            deadline = asyncio.get_running_loop().time() + 60
            while not all(f"Detected vehicle {k}:1" in "".join(lines) for k in (1, 2)):
                assert asyncio.get_running_loop().time() < deadline and proc.returncode is None, "".join(lines)
                await asyncio.sleep(0.2)
            assert r.placed >= 3 and not any(u.lost for u in r.per_uav)
        finally:
            if proc.returncode is None:
                proc.kill()
            await asyncio.wait_for(proc.wait(), 10)
            reader.cancel()
