"""The current Crazyflie firmware's onboard stack (the ``cf2`` profile), written from its C.

Modules mirror the firmware's files: :mod:`.types` (``stabilizer_types.h``), the PID and its
filters, the attitude, rate and position controllers (``controller_pid.c``), the power
distribution, the planner and its polynomials (``planner.c``, ``pptraj.c``), the commanders,
the Kalman estimator, the supervisor, and :mod:`.stack` which runs them as ``stabilizer.c``
does.
"""
