"""Visualisation: rerun logging of flights (``nanoflie fly --rerun FILE.rrd``, ``--rerun-spawn``).

Importing this package is cheap; rerun itself is imported when a recording starts.
"""

from nanoflie.viz.rerun_log import RerunObserver, RerunOptions, rerun_observer

__all__ = ["RerunObserver", "RerunOptions", "rerun_observer"]
