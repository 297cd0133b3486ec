"""Foreign autopilots for the adapter tests: implementations that are not skymason's own.

:mod:`tests.autopilots.mavsdk_server` builds simulated multicopters on MAVSDK's *server*
plugins (the code MAVSDK gives a program that acts as an autopilot), so command ACKs, mode
and arming rules, the parameter and the mission protocol are MAVSDK's, not the mock
autopilot's. See ``tests/autopilots/README.md``.
"""
