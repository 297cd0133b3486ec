# Root conftest: the mock autopilot's fixtures (mock_fleet, mavlink_client) for every test.
pytest_plugins = ["skymason.mock_autopilot.pytest_plugin"]
