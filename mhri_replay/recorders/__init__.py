"""Session recorders: the scenario simulator, importers, live capture."""
