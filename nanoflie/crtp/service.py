"""The CRTP services of a simulated Crazyflie, without sockets or threads.

:class:`CrtpService` takes one parsed packet and the sender's address and returns the
replies, each addressed to whoever sent the request. cflib has no retries and no timeouts
over UDP, so every request it waits on is answered, with an error code where the protocol
has one. Anything malformed is counted by kind in ``errors`` and reported through
``on_error``; nothing here raises on wire data. A port or channel the peer does not serve is
counted in ``ignored`` and reported once through ``on_warning``.

The ports of the current firmware (console output, memory, localization, generic and
high-level commanders, supervisor) are in :mod:`nanoflie.crtp.modern`; the param port in
:mod:`nanoflie.crtp.params`; who may command in :mod:`nanoflie.crtp.session`.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable

from nanoflie.crtp import logblocks as lb
from nanoflie.crtp import modern
from nanoflie.crtp.bridge import Cf2Surface, FirmwareBridge, Parameter
from nanoflie.crtp.console import ConsoleStream
from nanoflie.crtp.packets import (
    DEFAULT_FIRMWARE_VERSION,
    MAX_PAYLOAD,
    Address,
    Packet,
    Port,
    Reply,
    ServiceConfig,
    build_packet,
    parse_rpyt,
    read_u16,
)
from nanoflie.crtp.params import ParamPort
from nanoflie.crtp.session import Session, refusal_notice, takeover_notice
from nanoflie.crtp.toc import (
    CMD_TOC_INFO_V1,
    CMD_TOC_INFO_V2,
    CMD_TOC_ITEM_V1,
    CMD_TOC_ITEM_V2,
    Toc,
    build_toc,
)
from nanoflie.firmware.cf2.guard import first_nonfinite

__all__ = ["CrtpService"]

LINK_MAGIC = b"Bitcraze Crazyflie"
SCAN_PROBE = b"\xff"
MAX_NOTICE_PACKETS = 64  # session notices waiting to go out, all addresses together
CONSOLE_BURST = 16  # console packets handed to the link per timer run

# Log control commands (log.c).
LOG_DELETE, LOG_START, LOG_STOP, LOG_RESET = 2, 3, 4, 5
LOG_CREATE_V1, LOG_APPEND_V1, LOG_CREATE_V2, LOG_APPEND_V2, LOG_START_V2 = 0, 1, 6, 7, 8

PORT_NAMES = {p.value: p.name.lower() for p in Port}


class CrtpService:
    """Protocol state of one simulated Crazyflie. Not thread-safe: one caller at a time."""

    def __init__(
        self,
        bridge: FirmwareBridge,
        config: ServiceConfig | None = None,
        on_error: Callable[[str, str], None] | None = None,
        on_warning: Callable[[str, str], None] | None = None,
    ):
        self.bridge = bridge
        self.config = config or ServiceConfig()
        self.on_error = on_error
        self.on_warning = on_warning
        self.errors: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        log_vars = list(bridge.log_variables())
        self.log_toc: Toc = build_toc("log", [(v.name, v.ctype, False) for v in log_vars])
        self._log_getters = [v.get for v in log_vars]
        self.param = ParamPort(bridge.parameters(), self.error)
        self.logs = lb.ClientLogBlocks(self.log_toc)  # one block table per client
        self.session = Session()
        self.console = ConsoleStream()
        self._notices: deque[tuple[Address, bytes]] = deque(maxlen=MAX_NOTICE_PACKETS)
        self._warned: set[str] = set()
        self._told_nonfinite: set[tuple[str, Address]] = set()
        self.connections = 0
        self.setpoints = 0
        self.log_packets = 0
        self.cf2: Cf2Surface | None = getattr(bridge, "cf2", None)
        self.ports = modern.ModernPorts(self)

    # -- compatibility views ----------------------------------------------------------
    @property
    def client(self) -> Address | None:
        """The address in command, or before anyone commanded the one that linked last."""
        return self.session.reader

    @property
    def params(self) -> list[Parameter]:
        return self.param.params

    @property
    def param_toc(self) -> Toc:
        return self.param.toc

    @property
    def param_v2(self) -> bool:
        return self.param.v2

    # -- bookkeeping --------------------------------------------------------------
    def error(self, kind: str, detail: str) -> None:
        self.errors[kind] += 1
        if self.on_error is not None:
            self.on_error(kind, detail)

    def warn_once(self, key: str, detail: str) -> None:
        """``detail`` goes to ``on_warning`` the first time ``key`` is seen."""
        if key in self._warned or len(self._warned) > 256:
            return
        self._warned.add(key)
        if self.on_warning is not None:
            self.on_warning("unserved", detail)

    def unserved(self, pk: Packet, what: str = "") -> list:
        """Count (and warn once about) a port or channel the peer does not serve."""
        name = PORT_NAMES.get(pk.port, f"port_{pk.port}")
        key = f"{name}_{pk.channel}"
        self.ignored[key] += 1
        self.warn_once(key, f"CRTP port {pk.port} ({name}) channel {pk.channel} is not served "
                       f"by the simulated Crazyflie{': ' + what if what else ''}; its packets "
                       "are counted (stats().ignored) and dropped")
        return []

    def notify(self, addr: Address, text: str) -> None:
        """Console text for ``addr`` alone (session notices)."""
        data = text.encode("ascii", "replace")
        for i in range(0, len(data), MAX_PAYLOAD):
            self._notices.append((addr, build_packet(Port.CONSOLE, 0, data[i : i + MAX_PAYLOAD])))

    def refuse(self, addr: Address, kind: str) -> None:
        """A command from an address that does not own the session: counted, told once."""
        self.error("not_owner", f"{kind} from {addr[0]}:{addr[1]}, which does not own the "
                   f"session ({self._owner_text()} does)")
        if self.session.refuse(addr, kind):
            self.notify(addr, refusal_notice(self.session.owner, self.session.lease_s))

    def refuse_nonfinite(self, what: str, named, addr: Address) -> bool:
        """True when a value in ``named`` ((name, value) pairs) is NaN or infinite: the packet
        is then refused, counted as ``nonfinite``, logged, and told once on the console."""
        named = list(named)
        bad = first_nonfinite(named)
        if bad is None:
            return False
        value = dict(named)[bad]
        self.error("nonfinite", f"{what} from {addr[0]}:{addr[1]} with {bad} = {value}: "
                   "refused (a NaN or inf must not reach the controller or the estimator)")
        if (what, addr) not in self._told_nonfinite and len(self._told_nonfinite) < 1024:
            self._told_nonfinite.add((what, addr))  # once per kind for each client
            self.console.write(f"nanoflie: refused a {what}: {bad} is {value}; every "
                               "non-finite one is dropped\n")
        return True

    def _owner_text(self) -> str:
        owner = self.session.owner
        return "nobody" if owner is None else f"{owner[0]}:{owner[1]}"

    # -- dispatch -----------------------------------------------------------------
    def handle(self, pk: Packet, addr: Address, now: float) -> list[Reply]:
        self.session.heard(addr, now)
        self.logs.heard(addr, now)
        if modern.is_command(pk) and not self.session.may_command(addr, now):
            out = self.ports.refused(pk, addr)
        else:
            if modern.is_command(pk):
                self._claim(addr, now)
            handler = _HANDLERS.get(pk.port)
            if handler is None:
                self.unserved(pk)
                return []
            out = handler(self, pk, addr, now)
            if modern.is_stop(pk):
                self.session.release(addr)
        return [(addr, build_packet(port, ch, payload)) for port, ch, payload in out]

    def handle_null(self, datagram: bytes, addr: Address) -> list[Reply]:
        """A null packet: the one-byte scan probe gets a one-byte null reply."""
        if datagram == SCAN_PROBE:
            return [(addr, SCAN_PROBE)]
        self.ignored["null"] += 1
        return []

    # -- link control (15) ----------------------------------------------------------
    def _linkctrl(self, pk: Packet, addr: Address, now: float):
        if pk.channel == 0:  # echo (cflib's 10 Hz latency ping)
            return [(Port.LINKCTRL, 0, pk.payload)]
        if pk.channel == 1:  # source: a new connection starts here
            self.new_connection(addr)
            return [(Port.LINKCTRL, 1, LINK_MAGIC.ljust(MAX_PAYLOAD, b"\0"))]
        self.ignored["linkctrl_sink"] += 1
        return []

    def new_connection(self, addr: Address) -> None:
        """``addr`` linked. Linking takes nothing: commands do (docs/crtp.md, "Sessions")."""
        self.session.handshake(addr)
        self.connections += 1

    def _claim(self, addr: Address, now: float) -> None:
        """``addr`` commands: it owns the vehicle; a takeover is told, logged and counted."""
        idle_s = now - self.session.last_command
        previous = self.session.command(addr, now)
        if previous is None:
            return
        self.notify(previous, takeover_notice(addr, idle_s))
        if self.on_warning is not None:
            self.on_warning("session", f"client {addr[0]}:{addr[1]} now commands the vehicle "
                            f"after {previous[0]}:{previous[1]}, which was told on its console")

    # -- platform (13) ------------------------------------------------------------
    def _platform(self, pk: Packet, addr: Address, now: float):
        if pk.channel != 1:
            return self.unserved(pk, "only the version channel (1) is")
        if not pk.payload:
            self.error("truncated", "platform version request without a command")
            return []
        cmd, cf2 = pk.payload[0], self.cf2
        if cmd == 0:
            pv = self.config.protocol_version & 0xFF
            if cf2 is not None:  # the current firmware writes an int: 4 bytes
                return [(Port.PLATFORM, 1, bytes((0, pv, 0, 0, 0)))]
            return [(Port.PLATFORM, 1, bytes((0, pv)))]
        if cmd == 1 or (cmd == 2 and cf2 is not None):
            text = self.config.firmware_version
            if cf2 is not None:
                if cmd == 2:
                    text = cf2.device_type_name()
                elif text == DEFAULT_FIRMWARE_VERSION:
                    text = cf2.firmware_version()
            name = text.encode("ascii", "replace")[: MAX_PAYLOAD - 1]
            return [(Port.PLATFORM, 1, bytes((cmd,)) + name)]
        self.error("unknown_command", f"platform version command {cmd}")
        return []

    # -- TOC (shared by log 5:0 and param 2:0) ----------------------------------------
    def _toc(self, toc: Toc, port: int, payload: bytes):
        if not payload:
            self.error("truncated", f"port {port} TOC request without a command")
            return []
        cmd = payload[0]
        if cmd == CMD_TOC_INFO_V2:
            if toc.kind == "param":
                self.param.v2 = True
            return [(port, 0, toc.info_v2())]
        if cmd == CMD_TOC_ITEM_V2:
            index = read_u16(payload, 1)
            if index is None:
                self.error("truncated", f"port {port} TOC item request without an id")
                return [(port, 0, bytes((CMD_TOC_ITEM_V2,)))]
            if index >= len(toc):
                self.error("bad_toc_index", f"{toc.kind} TOC index {index} of {len(toc)}")
            return [(port, 0, toc.item_v2(index))]
        if cmd == CMD_TOC_INFO_V1:
            if toc.kind == "param":
                self.param.v2 = False
            return [(port, 0, toc.info_v1())]
        if cmd == CMD_TOC_ITEM_V1:
            index = payload[1] if len(payload) > 1 else 0
            return [(port, 0, toc.item_v1(index))]
        self.error("unknown_command", f"port {port} TOC command {cmd}")
        return []

    # -- log (5) -------------------------------------------------------------------
    def _log(self, pk: Packet, addr: Address, now: float):
        if pk.channel == 0:
            return self._toc(self.log_toc, Port.LOG, pk.payload)
        if pk.channel != 1:
            self.ignored[f"log_{pk.channel}"] += 1
            return []
        p = pk.payload
        if not p:
            self.error("truncated", "log control packet without a command")
            return []
        cmd = p[0]
        if cmd == LOG_RESET:  # this client's blocks only: another's stream goes on
            self.logs.drop(addr)
            return [(Port.LOG, 1, bytes((LOG_RESET, 0, 0)))]
        if len(p) < 2:
            self.error("truncated", f"log control command {cmd} without a block id")
            return [(Port.LOG, 1, bytes((cmd, 0, lb.EINVAL)))]
        block = p[1]
        err = self._log_control(cmd, block, p, addr, now)
        if err != lb.OK:
            self.error(f"log_err_{err}", f"log command {cmd} block {block}: error {err}")
        return [(Port.LOG, 1, bytes((cmd, block, err)))]

    def _log_control(self, cmd: int, block: int, p: bytes, addr: Address, now: float) -> int:
        blocks = self.logs.table(addr, now)
        if cmd in (LOG_CREATE_V2, LOG_CREATE_V1):
            entries = lb.parse_entries(p[2:], v2=cmd == LOG_CREATE_V2)
            return blocks.create(block, entries, addr)
        if cmd in (LOG_APPEND_V2, LOG_APPEND_V1):
            return blocks.append(block, lb.parse_entries(p[2:], v2=cmd == LOG_APPEND_V2))
        if cmd == LOG_START:
            if len(p) < 3:
                return lb.EINVAL
            return blocks.start(block, p[2] * 10, now)
        if cmd == LOG_START_V2:
            period = read_u16(p, 2)
            return lb.EINVAL if period is None else blocks.start(block, period, now)
        if cmd == LOG_STOP:
            return blocks.stop(block)
        if cmd == LOG_DELETE:
            return blocks.delete(block)
        return lb.ENOEXEC

    def next_log_due(self) -> float | None:
        return self.logs.next_due()

    def due_log_packets(self, now: float) -> list[Reply]:
        out = []
        due = self.logs.pop_due(now)
        if not due:
            return out
        try:
            t_ms = int(self.bridge.time_ms())
        except Exception as exc:
            self.error("bridge_time", repr(exc))
            t_ms = 0
        for block in due:
            if block.owner is None:
                continue
            payload, failures = lb.sample_block(block, self._log_getters, t_ms)
            if failures:
                self.error("bridge_get", f"{failures} log getters raised in block {block.block_id}")
            block.packets_sent += 1
            self.log_packets += 1
            out.append((block.owner, build_packet(Port.LOG, 2, payload)))
        return out

    # -- console (0, downlink) --------------------------------------------------------
    def due_console_packets(self) -> list[Reply]:
        """Session notices, then the firmware's console text, for the owner. Text printed
        while nobody is linked waits (bounded, as in the radio's queue)."""
        out = [self._notices.popleft() for _ in range(len(self._notices))]
        if self.cf2 is not None:
            try:
                text = self.cf2.take_console()
            except Exception as exc:
                self.error("bridge_console", repr(exc))
                text = ""
            if text:
                self.console.write(text)
        owner = self.session.reader
        if owner is not None and self.console.pending():
            packets = self.console.take(CONSOLE_BURST)
            out += [(owner, build_packet(Port.CONSOLE, 0, d)) for d in packets]
        return out

    # -- param (2) -------------------------------------------------------------------
    def _param(self, pk: Packet, addr: Address, now: float):
        if pk.channel == 0:
            return self._toc(self.param.toc, Port.PARAM, pk.payload)
        if pk.channel == 1:
            out = self.param.read(pk.payload)
        elif pk.channel == 2:
            out = self.param.write(pk.payload)
        else:
            if pk.payload[:1] == b"\x01":
                self.ignored["param_value_updated_uplink"] += 1
            out = self.param.misc(pk.payload)
        return [(Port.PARAM, ch, payload) for ch, payload in out]

    def param_update_packet(self, name: str) -> Reply | None:
        """The peer-initiated 2:3 ``[01, id u16, value]`` for ``name``, to the client."""
        payload = self.param.update_payload(name)
        if self.client is None:
            return None
        return self.client, build_packet(Port.PARAM, 3, payload)

    # -- commander (3) ------------------------------------------------------------------
    def _commander(self, pk: Packet, addr: Address, now: float):
        if pk.channel != 0:
            return self.unserved(pk, "only channel 0 (roll, pitch, yaw rate, thrust) is")
        sp = parse_rpyt(pk.payload)
        if sp is None:
            self.error("truncated", f"RPYT setpoint of {len(pk.payload)} bytes, needs 14")
            return []
        if self.refuse_nonfinite("RPYT setpoint", (("roll", sp.roll_deg), ("pitch", sp.pitch_deg),
                                                   ("yawrate", sp.yawrate_deg_s)), addr):
            return []
        self.setpoints += 1
        try:
            self.bridge.on_setpoint(sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, sp.thrust)
        except Exception as exc:
            self.error("bridge_setpoint", repr(exc))
        return []


_HANDLERS = {
    Port.LINKCTRL: CrtpService._linkctrl,
    Port.PLATFORM: CrtpService._platform,
    Port.LOG: CrtpService._log,
    Port.PARAM: CrtpService._param,
    Port.COMMANDER: CrtpService._commander,
    Port.MEM: lambda svc, pk, addr, now: svc.ports.mem(pk),
    Port.COMMANDER_GENERIC: lambda svc, pk, addr, now: svc.ports.generic(pk, addr),
    Port.SUPERVISOR: lambda svc, pk, addr, now: svc.ports.supervisor(pk),
    Port.CONSOLE: lambda svc, pk, addr, now: svc.unserved(pk, "console output runs downlink"),
    Port.LOCALIZATION: lambda svc, pk, addr, now: svc.ports.localization(pk, addr),
    Port.SETPOINT_HL: lambda svc, pk, addr, now: svc.ports.high_level(pk, addr),
}
