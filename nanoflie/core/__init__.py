"""The shared vocabulary: messages, ports, errors, constants, random streams, options loading,
the jit shim and geometry."""
