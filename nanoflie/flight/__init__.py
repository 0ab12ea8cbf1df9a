"""The one flight loop, the mission, the assembler, and flight in simulation and on hardware."""
