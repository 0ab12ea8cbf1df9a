"""Who may command the simulated Crazyflie: the session policy (docs/crtp.md, "Sessions").

The client that linked last owns the vehicle. A link handshake (the link-control source
request, 15:1, which cflib sends once when it connects) from a new address is a takeover: the
previous owner's log blocks end, it is told so on its console, and the takeover is logged and
counted. A quick reconnect from a new socket therefore just works, and a client that is still
running learns why its stream stopped.

While an owner exists, packets from any other address that would change the vehicle
(setpoints, high-level commands, external positions, param and memory writes, log block
commands, arming) are refused, counted by kind, and answered so cflib never waits forever; the
refused address is told once on its console. Queries (TOCs, param reads, memory reads,
platform, echo) are answered for everyone. Emergency stops are served from any address. Until
the first handshake there is no owner and every address is served, as before sessions existed.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

Address = tuple[str, int]


@dataclass
class Session:
    owner: Address | None = None
    takeovers: int = 0
    refused: Counter[str] = field(default_factory=Counter)
    _told: set[Address] = field(default_factory=set)

    def may_command(self, addr: Address) -> bool:
        return self.owner is None or addr == self.owner

    def handshake(self, addr: Address) -> Address | None:
        """``addr`` linked; returns the previous owner it took over from (or None)."""
        previous = self.owner
        self.owner = addr
        self._told.discard(addr)
        if previous is not None and previous != addr:
            self.takeovers += 1
            return previous
        return None

    def refuse(self, addr: Address, kind: str) -> bool:
        """Count a refused ``kind`` from ``addr``; True the first time ``addr`` is refused
        since it last owned the link (the one time it is told why)."""
        self.refused[kind] += 1
        if addr in self._told or len(self._told) > 1024:
            return False
        self._told.add(addr)
        return True


def takeover_notice(new: Address, blocks: int) -> str:
    return (f"nanoflie: client {new[0]}:{new[1]} took over this Crazyflie; "
            f"your {blocks} log block(s) were stopped. Reconnect to take it back.\n")


def refusal_notice(owner: Address | None) -> str:
    who = "another client" if owner is None else f"{owner[0]}:{owner[1]}"
    return (f"nanoflie: refused: {who} owns this Crazyflie now; commands from this "
            "client are ignored. Reconnect to take over.\n")
