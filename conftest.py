# Root conftest: the mock autopilot's fixtures (mock_fleet, mavlink_client) for every test.
pytest_plugins = ["mock_autopilot.pytest_plugin"]
