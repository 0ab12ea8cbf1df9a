"""Who may command the simulated Crazyflie: the session policy (docs/crtp.md, "Sessions").

A real Crazyflie has one radio link, and it runs whatever arrives on it. Over UDP many clients
can talk to one vehicle at once, so the peer keeps one of them in command: ownership goes with
commands, not connections.

- **Commands** (setpoints, high-level commands, external positions, param and memory writes,
  arming) claim the vehicle. The first address to command owns it, and each of its commands
  renews the claim.
- **Reading never takes a vehicle.** Linking (the 15:1 handshake), TOCs, param and memory
  reads, log blocks (one table per client), console, platform and echo are served for everyone
  and change no ownership. A cfclient opened to watch a flight, or a monitoring script
  restarted, leaves the flying client in command.
- **While the owner is active**, commands from any other address are refused, counted by kind,
  and answered so cflib never waits forever; the refused address is told once on its console.
  The owner is active while it has commanded within ``lease_s`` and its link is alive (any
  packet within ``alive_s``: cflib pings every 100 ms while its link is open).
- **A stop gives the vehicle up**: a zero-thrust RPYT setpoint (what cflib's ``close_link``
  sends), a stop setpoint or a high-level stop from the owner ends its claim at once.
- **A takeover** happens when another address commands after the owner stopped commanding
  (``lease_s``), closed its link (``alive_s``) or sent a stop: the new address owns the
  vehicle, the previous owner is told on its console, the takeover is logged and counted. A
  quick reconnect from a new socket therefore takes over at once (cflib's ``close_link``
  sends a stop) or as soon as the old link is silent.
- Emergency stops are served from any address.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

Address = tuple[str, int]

LEASE_S = 2.0  # the supervisor's watchdog: without setpoints for 2 s the motors stop anyway
ALIVE_S = 0.5  # five of cflib's 100 ms pings
MAX_LINKS = 256  # linked addresses remembered


@dataclass
class Session:
    lease_s: float = LEASE_S
    alive_s: float = ALIVE_S
    owner: Address | None = None  # the address in command
    linked: Address | None = None  # the address that linked last
    last_command: float = -math.inf  # when the owner last commanded
    last_heard: float = -math.inf  # when the owner last sent anything
    takeovers: int = 0
    refused: Counter[str] = field(default_factory=Counter)
    _told: set[Address] = field(default_factory=set)
    _links: dict[Address, None] = field(default_factory=dict)  # addresses that linked, in order

    def heard(self, addr: Address, now: float) -> None:
        """Any packet from ``addr`` at ``now``."""
        if addr == self.owner:
            self.last_heard = now

    def may_command(self, addr: Address, now: float) -> bool:
        return addr == self.owner or not self.owner_active(now)

    def owner_active(self, now: float) -> bool:
        return (self.owner is not None and now - self.last_command <= self.lease_s
                and now - self.last_heard <= self.alive_s)

    def command(self, addr: Address, now: float) -> Address | None:
        """``addr`` commanded (``may_command`` said yes): it owns the vehicle from now on.
        Returns the previous owner when this was a takeover."""
        previous = self.owner
        self.owner, self.last_command, self.last_heard = addr, now, now
        if previous is not None and previous != addr:
            self.takeovers += 1
            self._told.discard(addr)
            return previous
        return None

    def release(self, addr: Address) -> None:
        """``addr`` sent a stop: if it owns the vehicle, anyone may command it from now on."""
        if addr == self.owner:
            self.last_command = -math.inf

    def handshake(self, addr: Address) -> None:
        """``addr`` linked: it becomes the console's reader when no linked client commands."""
        self.linked = addr
        self._links.pop(addr, None)
        self._links[addr] = None
        if len(self._links) > MAX_LINKS:
            del self._links[next(iter(self._links))]

    @property
    def reader(self) -> Address | None:
        """Who gets the firmware's console and param updates: the owner if it linked (a raw
        tool that never linked gets no console text), else the last client to link."""
        return self.owner if self.owner in self._links else self.linked

    def refuse(self, addr: Address, kind: str) -> bool:
        """Count a refused ``kind`` from ``addr``; True the first time ``addr`` is refused
        since it last owned the vehicle (the one time it is told why)."""
        self.refused[kind] += 1
        if addr in self._told or len(self._told) > 1024:
            return False
        self._told.add(addr)
        return True


def takeover_notice(new: Address, idle_s: float) -> str:
    why = (f"sent no command for {idle_s:.1f} s or closed its link" if math.isfinite(idle_s)
           else "stopped it")
    return (f"nanoflie: client {new[0]}:{new[1]} now commands this Crazyflie (this client had "
            f"{why}); commands from here are refused while it does. Your log blocks go on.\n")


def refusal_notice(owner: Address | None, lease_s: float) -> str:
    who = "another client" if owner is None else f"{owner[0]}:{owner[1]}"
    return (f"nanoflie: refused: {who} commands this Crazyflie; commands from this client are "
            f"ignored until it has sent none for {lease_s:.1f} s or closed its link.\n")
