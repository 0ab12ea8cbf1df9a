"""The onboard firmware the simulated vehicle runs: commander, fusion, PIDs, mixer."""
