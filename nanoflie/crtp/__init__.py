"""The simulated Crazyflie's CRTP peer: cflib connects to it over ``udp://``.

See ``peer.CrtpPeer`` (the server), ``bridge.FirmwareBridge`` (the seam to the simulated
firmware) and ``bridge.FakeFirmware`` (for tests).
"""

from nanoflie.crtp.bridge import (
    Cf2Surface,
    FakeCf2,
    FakeFirmware,
    FirmwareBridge,
    LogVariable,
    Parameter,
    standard_log_names,
    standard_param_names,
)
from nanoflie.crtp.peer import CrtpPeer, PeerOptions, PeerStats
from nanoflie.crtp.throttle import LinkOptions

__all__ = [
    "Cf2Surface", "CrtpPeer", "FakeCf2", "FakeFirmware", "FirmwareBridge", "LinkOptions",
    "LogVariable", "Parameter",
    "PeerOptions", "PeerStats", "standard_log_names", "standard_param_names",
]
