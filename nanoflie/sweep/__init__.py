"""``nanoflie sweep``: grids of scenario overrides x seeds."""
