"""Start ArduCopter SITL instances (real ArduPilot firmware) for a mission: ``skymason sitl``.

The library::

    from skymason.mission.sitl import SitlFleet, mission_homes, sitl_binary

    homes = mission_homes(cfg, origin)                 # where the deconfliction plan starts UAV k
    async with SitlFleet(homes, speedup=4.0) as fleet:  # UAV k = system id k, its own temp dir
        result = await fly(cfg, fleet.urls, backend="mavlink", speedup=fleet.speedup, origin=origin)
        # fleet.mavsdk_urls for backend="mavsdk"; fleet.kill(2) ends UAV 2's process (a crash)

:class:`SitlFleet` (an async context manager) starts one ``arducopter`` process per home, each
in its own temporary working directory (it writes ``eeprom.bin``, logs, and here its
``stdout.txt``/``stderr.txt``), with:

- ``--sysid k`` (k = 1..N; ``sysids=`` overrides, e.g. two instances as one id to test the
  start-up refusal), ``--home LAT,LON,ALT,0`` from ``homes[k - 1]``;
- ``--serial0 udpclient:HOST:PORT``: the firmware sends to the mission's port, which the mission
  listens on (:attr:`SitlFleet.urls` ``udpin:HOST:PORT``, :attr:`SitlFleet.mavsdk_urls`
  ``udpin://HOST:PORT``); free ports unless ``mission_ports`` is given;
- optional ``--serial1``/``--serial2 udpclient:HOST:PORT`` (``serial1=``/``serial2=``, one
  port per UAV): independent links for a site observer, a ground station or a test's recorder
  (:attr:`SitlFleet.serial1_urls`). These stream only what is asked for (SET_MESSAGE_INTERVAL);
- ``--speedup``, ``--defaults copter.parm,gripper.parm[,params.parm]``: ArduPilot's copter
  defaults, its simulated servo gripper, and ``params=`` (name -> value) written to a param
  file in the instance's directory;
- ``-I`` instance numbers chosen free on this machine (each instance also binds UDP
  5501+10*I and TCP 5760..5763+10*I), under a lock file shared by every :class:`SitlFleet`.

Leaving the ``async with`` (normally, on an error, on cancellation) kills every process it
started (SIGTERM, then SIGKILL) and removes the directories unless ``keep_dirs``.

The binary: ``binary=``, else ``$SKYMASON_ARDUPILOT_SITL``, else
``../shared/ardupilot/bin/arducopter`` next to the repository (:func:`sitl_binary`); the param
files are looked up in ``../params`` next to the binary. :func:`sitl_unavailable` says in one
line why SITL cannot run here (for a test's skip).

ArduCopter needs about 40-50 s of *simulated* time before arming is accepted (its EKF
converges); the adapters retry arming until then (:func:`~skymason.vehicles.startup.retry_refused`).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import fcntl
import os
import shlex
import shutil
import signal
import socket
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from skymason.mission.config import MissionConfig
from skymason.planner.errors import SkymasonError
from skymason.vehicles.geo import GeoOrigin, GlobalPosition, ned_to_global

__all__ = ["SitlFleet", "SitlInstance", "SitlError", "sitl_binary", "sitl_unavailable", "mission_homes",
           "free_udp_ports", "BINARY_ENV", "DEFAULT_SPEEDUP"]

BINARY_ENV = "SKYMASON_ARDUPILOT_SITL"
"""Environment variable naming the ``arducopter`` SITL binary."""

DEFAULT_SPEEDUP = 4.0
"""Simulation speed of ``skymason sitl``: comfortable for three instances on two cores."""

_REPO = Path(__file__).resolve().parent.parent
_LOCK = Path(tempfile.gettempdir()) / "skymason-sitl-instances.lock"
_MAX_INSTANCE = 200


class SitlError(SkymasonError):
    """ArduPilot SITL cannot be started (no binary, no free instance, a process that died at once)."""


def _candidates() -> Iterator[Path]:
    env = os.environ.get(BINARY_ENV)
    if env:
        yield Path(env).expanduser()
        return
    # the repository's sibling 'shared' folder; also from the working tree a git worktree may be in
    for base in (_REPO, Path.cwd()):
        yield (base / ".." / "shared" / "ardupilot" / "bin" / "arducopter").resolve()


def sitl_binary(binary: str | os.PathLike[str] | None = None) -> Path:
    """The ArduCopter SITL executable: ``binary``, else ``$SKYMASON_ARDUPILOT_SITL``, else
    ``../shared/ardupilot/bin/arducopter`` next to the repository. Raises :class:`SitlError`
    saying where it looked."""
    tried = [Path(binary).expanduser()] if binary is not None else list(_candidates())
    for p in tried:
        if p.is_file() and os.access(p, os.X_OK):
            return p.resolve()
    where = ", ".join(str(p) for p in dict.fromkeys(tried))
    raise SitlError(f"no ArduCopter SITL binary at {where}; set ${BINARY_ENV} to bin/arducopter of an ArduPilot "
                    "SITL build (./waf configure --board sitl && ./waf copter)")


def sitl_unavailable(binary: str | os.PathLike[str] | None = None) -> str | None:
    """One line saying why SITL cannot run here, or ``None`` if it can."""
    try:
        sitl_binary(binary)
    except SitlError as exc:
        return str(exc)
    return None


def _param_files(exe: Path) -> list[Path]:
    """ArduPilot's copter defaults and the simulated gripper, next to the binary (``../params``)."""
    d = exe.parent.parent / "params"
    files = [d / "copter.parm", d / "gripper.parm"]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise SitlError(f"SITL param file(s) missing: {', '.join(missing)} (expected next to {exe.parent})")
    return files


def free_udp_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct UDP ports free on ``host`` right now (the OS's choice)."""
    socks: list[socket.socket] = []
    ports: list[int] = []
    try:
        while len(ports) < n:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            socks.append(s)
            ports.append(s.getsockname()[1])
    finally:
        for s in socks:
            s.close()
    return ports


def mission_homes(cfg: MissionConfig, origin: GeoOrigin | tuple[float, float, float]) -> list[GeoOrigin]:
    """Where UAV k (1..N) of mission ``cfg`` (a :class:`~skymason.mission.config.MissionConfig`)
    boots, geodetic: the deconfliction plan's spawn point (as the mock fleet spawns,
    :func:`~skymason.mission.mavlink_backend.mock_layout`), else the line behind the stock
    (:func:`~skymason.mission.runner.spawn_point`), converted around the site ``origin``."""
    from skymason.mission.runner import (MAVLINK_SLOT_S, deconfliction_plan, prepare, spawn_point,
                                         vehicle_margin_m)

    prep = prepare(cfg)
    if cfg.deconflict:
        plan = deconfliction_plan(cfg, prep, cfg.uavs, vehicle_margin_m(cfg), MAVLINK_SLOT_S)
        points = [plan.spawn(k).as_tuple() for k in range(1, cfg.uavs + 1)]
    else:
        points = [spawn_point(prep.structure, k, cfg.uavs).as_tuple() for k in range(1, cfg.uavs + 1)]
    homes = []
    for p in points:
        g: GlobalPosition = ned_to_global(origin, p)
        homes.append(GeoOrigin(g.lat_deg, g.lon_deg, g.alt_m))
    return homes


def _port_free(kind: int, port: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def _instance_free(i: int) -> bool:
    """Nothing bound on the ports instance ``-I i`` binds (UDP 5501+10i, TCP 5760..5763+10i)."""
    return _port_free(socket.SOCK_DGRAM, 5501 + 10 * i) and all(
        _port_free(socket.SOCK_STREAM, 5760 + 10 * i + j) for j in range(4))


@dataclass
class SitlInstance:
    """One running ``arducopter``: UAV ``uav`` (its position in the fleet, 1..N)."""

    uav: int
    sysid: int
    instance: int
    """Its ``-I`` number."""
    home: GeoOrigin
    mission_port: int
    """The UDP port its SERIAL0 sends to (the mission listens there)."""
    workdir: Path
    process: asyncio.subprocess.Process
    serial1_port: int | None = None
    serial2_port: int | None = None
    killed: bool = field(default=False)

    @property
    def alive(self) -> bool:
        return self.process.returncode is None

    @property
    def stderr_path(self) -> Path:
        return self.workdir / "stderr.txt"

    @property
    def stdout_path(self) -> Path:
        return self.workdir / "stdout.txt"


class SitlFleet:
    """N ArduCopter SITL processes, UAV k = system id k (module docstring).

    ``homes``: UAV k's boot position, ``homes[k - 1]`` (e.g. :func:`mission_homes`);
    ``speedup``: SITL's ``--speedup`` (fly the mission with the same factor);
    ``mission_ports``: the UDP port of each UAV's SERIAL0 (default: free ports);
    ``serial1`` / ``serial2``: one UDP port per UAV for a second / third link (default: none);
    ``params``: extra parameters (name -> value) for every instance; ``sysids``: system ids
    (default 1..N); ``host``: where the links go (default loopback); ``binary``: see
    :func:`sitl_binary`; ``keep_dirs``: leave the working directories (logs) behind;
    ``model``: SITL's ``--model`` (default ``quad``)."""

    def __init__(self, homes: Sequence[GeoOrigin | tuple[float, float, float]], *, speedup: float = DEFAULT_SPEEDUP,
                 mission_ports: Sequence[int] | None = None, serial1: Sequence[int] | None = None,
                 serial2: Sequence[int] | None = None, params: Mapping[str, float] | None = None,
                 sysids: Sequence[int] | None = None, host: str = "127.0.0.1",
                 binary: str | os.PathLike[str] | None = None, keep_dirs: bool = False, model: str = "quad") -> None:
        n = len(homes)
        if n < 1:
            raise SitlError("a SITL fleet needs at least one home")
        for name, seq in (("mission_ports", mission_ports), ("serial1", serial1), ("serial2", serial2),
                          ("sysids", sysids)):
            if seq is not None and len(seq) != n:
                raise SitlError(f"{name}: {len(seq)} values for {n} instances")
        if not (speedup > 0):
            raise SitlError(f"speedup must be positive, got {speedup}")
        self.homes = [GeoOrigin(*h) for h in homes]
        self.speedup = float(speedup)
        self.host = host
        self.params = dict(params or {})
        self.sysids = list(sysids) if sysids is not None else list(range(1, n + 1))
        self.model = model
        self.keep_dirs = keep_dirs
        self._binary = binary
        self._mission_ports = list(mission_ports) if mission_ports is not None else None
        self._serial1 = list(serial1) if serial1 is not None else None
        self._serial2 = list(serial2) if serial2 is not None else None
        self.instances: list[SitlInstance] = []

    # -- the connection strings --------------------------------------------------------------
    @property
    def urls(self) -> list[str]:
        """pymavlink connection strings of the mission's links, UAV k at ``[k - 1]``: ``udpin:HOST:PORT``."""
        return [f"udpin:{self.host}:{i.mission_port}" for i in self.instances]

    @property
    def mavsdk_urls(self) -> list[str]:
        """MAVSDK connection URLs of the mission's links: ``udpin://HOST:PORT``."""
        return [f"udpin://{self.host}:{i.mission_port}" for i in self.instances]

    @property
    def serial1_urls(self) -> list[str]:
        """pymavlink ``udpin:`` strings of the SERIAL1 links (empty without ``serial1``)."""
        return [f"udpin:{self.host}:{i.serial1_port}" for i in self.instances if i.serial1_port is not None]

    @property
    def serial2_urls(self) -> list[str]:
        """pymavlink ``udpin:`` strings of the SERIAL2 links (empty without ``serial2``)."""
        return [f"udpin:{self.host}:{i.serial2_port}" for i in self.instances if i.serial2_port is not None]

    def instance(self, k: int) -> SitlInstance:
        """UAV ``k``'s instance (1..N)."""
        if not 1 <= k <= len(self.instances):
            raise SitlError(f"no UAV {k} in a fleet of {len(self.instances)}")
        return self.instances[k - 1]

    # -- life cycle ----------------------------------------------------------------------------
    async def __aenter__(self) -> SitlFleet:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def start(self) -> None:
        """Start every instance (returns once each process is up and has bound its ports; the
        firmware then needs ~45 s of simulated time before it arms). On any failure the ones
        already started are killed."""
        if self.instances:
            raise SitlError("this SITL fleet is already started")
        exe = sitl_binary(self._binary)
        defaults = _param_files(exe)
        n = len(self.homes)
        ports = self._mission_ports or free_udp_ports(n, self.host)
        try:
            for k in range(1, n + 1):
                self.instances.append(await self._start_one(exe, defaults, k, ports[k - 1]))
        except BaseException:
            await self.close()
            raise

    async def _start_one(self, exe: Path, defaults: list[Path], k: int, port: int) -> SitlInstance:
        home = self.homes[k - 1]
        workdir = Path(tempfile.mkdtemp(prefix=f"skymason-sitl-{k}-"))
        files = list(defaults) + _write_params(workdir, self.params)
        s1 = self._serial1[k - 1] if self._serial1 is not None else None
        s2 = self._serial2[k - 1] if self._serial2 is not None else None
        lock = _open_lock()  # held while the instance number is chosen and bound
        try:
            await asyncio.to_thread(fcntl.flock, lock, fcntl.LOCK_EX)
            inst = next((i for i in range(_MAX_INSTANCE) if _instance_free(i)), None)
            if inst is None:
                raise SitlError(f"no free SITL instance number in 0..{_MAX_INSTANCE - 1} (ports 5501+10*I, 5760+10*I)")
            argv = [str(exe), "--model", self.model, "--speedup", f"{self.speedup:g}", "-I", str(inst),
                    "--sysid", str(self.sysids[k - 1]),
                    "--defaults", ",".join(str(f) for f in files),
                    "--home", f"{home.lat_deg:.8f},{home.lon_deg:.8f},{home.alt_m:.3f},0",
                    "--serial0", f"udpclient:{self.host}:{port}"]
            if s1 is not None:
                argv += ["--serial1", f"udpclient:{self.host}:{s1}"]
            if s2 is not None:
                argv += ["--serial2", f"udpclient:{self.host}:{s2}"]
            out, err = _output_files(workdir, argv)
            with out, err:
                proc = await asyncio.create_subprocess_exec(*argv, cwd=workdir, stdin=asyncio.subprocess.DEVNULL,
                                                            stdout=out, stderr=err, start_new_session=True)
            instance = SitlInstance(k, self.sysids[k - 1], inst, home, port, workdir, proc, s1, s2)
            # hold the lock until the process has bound its ports (or died): no other fleet picks this -I
            for _ in range(100):
                if proc.returncode is not None or not _port_free(socket.SOCK_DGRAM, 5501 + 10 * inst):
                    break
                await asyncio.sleep(0.05)
        finally:
            lock.close()
        if proc.returncode is not None:
            tail = instance.stderr_path.read_text(errors="replace")[-400:].strip()
            raise SitlError(f"SITL UAV {k} (-I {inst}) exited at once with status {proc.returncode}: {tail}")
        return instance

    async def kill(self, k: int, sig: int = signal.SIGKILL) -> None:
        """End UAV ``k``'s process (SIGKILL by default: the vehicle vanishes, as in a crash)."""
        inst = self.instance(k)
        inst.killed = True
        await _end(inst.process, sig)

    async def close(self) -> None:
        """Kill every process (SIGTERM, SIGKILL after 2 s) and remove the working directories."""
        for inst in self.instances:
            with contextlib.suppress(Exception):
                await _end(inst.process, signal.SIGTERM)
        if not self.keep_dirs:
            for inst in self.instances:
                shutil.rmtree(inst.workdir, ignore_errors=True)

    def describe(self) -> list[str]:
        """One line per UAV: its system id, home, links and directory (``skymason sitl`` prints them)."""
        lines = []
        for i in self.instances:
            links = f"mission udpin:{self.host}:{i.mission_port} (MAVSDK udpin://{self.host}:{i.mission_port})"
            if i.serial1_port is not None:
                links += f", serial1 udpin:{self.host}:{i.serial1_port}"
            if i.serial2_port is not None:
                links += f", serial2 udpin:{self.host}:{i.serial2_port}"
            lines.append(f"UAV {i.uav}: system id {i.sysid}, -I {i.instance}, home {i.home.lat_deg:.7f},"
                         f"{i.home.lon_deg:.7f},{i.home.alt_m:.2f}; {links}; pid {i.process.pid}, {i.workdir}")
        return lines


def _write_params(workdir: Path, params: Mapping[str, float]) -> list[Path]:
    """``params`` as an ArduPilot param file in ``workdir`` (none if empty)."""
    if not params:
        return []
    path = workdir / "params.parm"
    path.write_text("".join(f"{name} {value:g}\n" for name, value in params.items()), encoding="utf-8")
    return [path]


def _open_lock() -> IO[str]:
    return open(_LOCK, "a+")


def _output_files(workdir: Path, argv: Sequence[str]) -> tuple[IO[bytes], IO[bytes]]:
    """The instance's stdout/stderr files (and its command line in ``command.txt``)."""
    (workdir / "command.txt").write_text(" ".join(shlex.quote(x) for x in argv) + "\n", encoding="utf-8")
    return open(workdir / "stdout.txt", "wb"), open(workdir / "stderr.txt", "wb")


async def _end(proc: asyncio.subprocess.Process, sig: int) -> None:
    if proc.returncode is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
        try:
            await asyncio.wait_for(proc.wait(), 2.0)
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()


# -- skymason sitl ------------------------------------------------------------------------------

def add_parser(sub: argparse._SubParsersAction[Any],
               add_mission_options: Callable[[argparse.ArgumentParser], None]) -> None:
    """Register ``skymason sitl`` on the subcommands ``sub``, with the mission's options."""
    p = sub.add_parser("sitl", help="start ArduCopter SITL instances (real ArduPilot firmware) laid out for a mission, "
                                    "print their connection strings and run until Ctrl-C")
    add_mission_options(p)
    p.add_argument("--speedup", type=float, default=DEFAULT_SPEEDUP, metavar="K",
                   help=f"SITL's simulation speed; fly the mission with the same --speedup (default: {DEFAULT_SPEEDUP:g})")
    p.add_argument("--origin", metavar="LAT,LON,ALT", default=None,
                   help="the site origin the homes are laid out around (default: the structure file's origin, else "
                        "PX4/ArduPilot SITL's Zurich home 47.397742,8.545594,488); give the mission the same --origin")
    p.add_argument("--port-base", type=int, default=0, metavar="PORT",
                   help="UAV k's SERIAL0 sends to UDP PORT+k-1, where the mission listens (default: free ports)")
    p.add_argument("--serial1-port", type=int, action="append", default=[], metavar="PORT",
                   help="a second link per UAV (a site observer, a ground station): UAV k's SERIAL1 sends to the k-th "
                        "PORT (repeat once per UAV)")
    p.add_argument("--serial2-port", type=int, action="append", default=[], metavar="PORT",
                   help="a third link per UAV, as --serial1-port")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="an ArduPilot parameter for every instance (repeatable), e.g. --param DISARM_DELAY=10")
    p.add_argument("--binary", default=None, metavar="PATH",
                   help=f"the arducopter SITL binary (default: ${BINARY_ENV}, else ../shared/ardupilot/bin/arducopter "
                        "next to the repository)")
    p.add_argument("--keep-dirs", action="store_true", help="keep each instance's working directory (logs) on exit")


def parse_params(items: Sequence[str]) -> dict[str, float]:
    """``NAME=VALUE`` strings as parameters (ArduPilot names: upper case, digits, underscores, at most 16).

    >>> parse_params(["DISARM_DELAY=10", "SIM_GPS1_ENABLE=0"])
    {'DISARM_DELAY': 10.0, 'SIM_GPS1_ENABLE': 0.0}
    """
    import re

    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not re.fullmatch(r"[A-Z][A-Z0-9_]{0,15}", name):
            raise SitlError(f"--param {item[:40]!r}: expected NAME=VALUE with an ArduPilot parameter name")
        try:
            out[name] = float(value)
        except ValueError:
            raise SitlError(f"--param {name}: {value[:40]!r} is not a number") from None
    return out


def run_cli(cfg: MissionConfig, a: argparse.Namespace, origin: GeoOrigin | None) -> int:
    """``skymason sitl``: start the fleet of mission ``cfg``, print it and the ``skymason run`` line, wait for a signal."""
    import sys

    from skymason.mission.runner import prepare
    from skymason.vehicles.geo import DEFAULT_HOME

    cfg.validate()
    n = cfg.uavs
    for name, ports in (("--serial1-port", a.serial1_port), ("--serial2-port", a.serial2_port)):
        if ports and len(ports) != n:
            raise SitlError(f"{name} given {len(ports)} times for {n} UAVs: once per UAV")
    if not (a.speedup > 0 and a.speedup <= 100):
        raise SitlError(f"--speedup must be in (0, 100], got {a.speedup}")
    geo = prepare(cfg).structure.geo_origin
    if origin is None and geo is not None:
        origin = GeoOrigin(*geo)
    origin = origin or DEFAULT_HOME
    fleet = SitlFleet(mission_homes(cfg, origin), speedup=a.speedup,
                      mission_ports=[a.port_base + k for k in range(n)] if a.port_base else None,
                      serial1=a.serial1_port or None, serial2=a.serial2_port or None,
                      params=parse_params(a.param), binary=a.binary, keep_dirs=a.keep_dirs)

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        async with fleet:
            for line in fleet.describe():
                print(line)
            connect = " ".join(f"--connect {u}" for u in fleet.urls)
            print(f"site origin {origin.lat_deg:.7f},{origin.lon_deg:.7f},{origin.alt_m:g}; speedup {fleet.speedup:g}; "
                  "ArduCopter arms after ~45 s of simulated time (the mission retries until then)")
            mission_args = " ".join(shlex.quote(x) for x in _mission_argv(getattr(a, "argv", [])))
            print(f"fly: skymason run --backend mavlink {mission_args + ' ' if mission_args else ''}"
                  f"--speedup {fleet.speedup:g} --origin {origin.lat_deg:.7f},{origin.lon_deg:.7f},{origin.alt_m:g} "
                  f"{connect}", flush=True)
            print("(MAVSDK: --backend mavsdk with --connect " + " --connect ".join(fleet.mavsdk_urls) + ")", flush=True)
            died = asyncio.ensure_future(_first_exit(fleet))
            waiter = asyncio.ensure_future(stop.wait())
            await asyncio.wait({died, waiter}, return_when=asyncio.FIRST_COMPLETED)
            for t in (died, waiter):
                t.cancel()
            for inst in fleet.instances:
                if not inst.alive:
                    print(f"skymason: UAV {inst.uav}'s SITL exited with status {inst.process.returncode} "
                          f"(see {inst.stderr_path})", file=sys.stderr)
                    return 1
            print("stopping the SITL instances", file=sys.stderr)
        return 0

    return asyncio.run(main())


_SITL_ONLY = {"--speedup": 1, "--origin": 1, "--port-base": 1, "--serial1-port": 1, "--serial2-port": 1, "--param": 1,
              "--binary": 1, "--keep-dirs": 0}


def _mission_argv(argv: Sequence[str]) -> list[str]:
    """The mission's options of a ``skymason sitl`` command line (for its ``skymason run`` line).

    >>> _mission_argv(["sitl", "--uavs", "2", "--speedup", "4", "--fail-prob=0", "--keep-dirs"])
    ['--uavs', '2', '--fail-prob=0']
    """
    args = list(argv)
    out: list[str] = []
    skip = 0
    for x in args[1:] if args[:1] == ["sitl"] else args:
        if skip:
            skip -= 1
            continue
        name = x.split("=", 1)[0]
        if name in _SITL_ONLY:
            skip = _SITL_ONLY[name] if "=" not in x else 0
            continue
        out.append(x)
    return out


async def _first_exit(fleet: SitlFleet) -> None:
    await asyncio.wait({asyncio.ensure_future(i.process.wait()) for i in fleet.instances},
                       return_when=asyncio.FIRST_COMPLETED)
