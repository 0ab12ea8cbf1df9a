"""Side-stream ports and wire formats, shared by serve and the hardware readers."""
