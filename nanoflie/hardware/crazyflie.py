"""A real (or served) Crazyflie as the :class:`~nanoflie.core.ports.Vehicle` port, through cflib.

:class:`CflibVehicle` connects by URI (``radio://0/80/2M/E7E7E7E7E7`` or
``udp://127.0.0.1:19850`` for ``nanoflie serve``), caches the TOCs, starts up to four log blocks
(attitude ``stabilizer.*``, IMU ``gyro.*`` + ``acc.*``, battery ``pm.*``; barometer ``baro.*``
when ``baro_period_ms`` > 0) and turns their callbacks into a queue of
:class:`~nanoflie.core.messages.Attitude`, :class:`ImuSample`, :class:`Battery` and :class:`Baro`
messages, stamped on the host clock (see :mod:`.clocksync`: pings on the
LINKCTRL echo channel plus the log packets' firmware stamps).

Never hangs: cflib has no timeouts over UDP, so every blocking cflib call runs under
:func:`call_with_timeout`, the connection waits on events with timeouts, and a watchdog
declares the link lost when nothing has come back for ``link_timeout_s`` (the echo pings
come back every ``ping_period_s`` on a live link). Link loss (cflib's ``connection_lost`` or
``disconnected``, or the watchdog) records a :class:`~nanoflie.core.errors.LinkError`:
:meth:`send_setpoint` raises it at once, :meth:`telemetry` after it has handed out what
arrived before the loss.

Usage::

    with CflibVehicle("udp://127.0.0.1:19850") as cf:
        cf.send_setpoint(Setpoint(0.0, 0.0, 0.0, 0.0, 30000))
        for msg in cf.telemetry(): ...
"""

from __future__ import annotations

import logging
import math
import queue
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from nanoflie.core.config import bounded
from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.errors import LinkError
from nanoflie.core.geometry.rotation import quat_from_rpy
from nanoflie.core.messages import Attitude, Baro, Battery, ImuSample, Setpoint
from nanoflie.hardware._optional import require
from nanoflie.hardware.clocksync import ClockEstimate, ClockSync, ClockSyncOptions

logger = logging.getLogger(__name__)

PING_MARK = 0x4E  # first byte of our echo pings; cflib's own latency pings use 0x00
LOG_PACKET_OVERHEAD_B = 5  # CRTP header, block id, 24-bit stamp
FLOAT_B = 4
T = TypeVar("T")

ATTITUDE_VARS = ("stabilizer.roll", "stabilizer.pitch", "stabilizer.yaw")
IMU_VARS = ("gyro.x", "gyro.y", "gyro.z", "acc.x", "acc.y", "acc.z")
BATTERY_VARS = ("pm.vbat", "pm.batteryLevel")
BATTERY_VAR_BYTES = 4 + 1
BARO_VARS = ("baro.asl", "baro.temp", "baro.pressure")


@dataclass(frozen=True)
class CflibOptions:
    attitude_period_ms: int = bounded(10, 0, 2540, "0 disables; a multiple of 10")
    imu_period_ms: int = bounded(10, 0, 2540, "0 disables; a multiple of 10")
    battery_period_ms: int = bounded(100, 0, 2540, "0 disables; a multiple of 10")
    baro_period_ms: int = bounded(0, 0, 2540, "0 (default) disables; a multiple of 10")
    cache_dir: str = "~/.cache/nanoflie/cflib-toc"
    connect_timeout_s: float = bounded(10.0, 0.1, 120.0, "TOC download without a cache is slow")
    call_timeout_s: float = bounded(2.0, 0.05, 60.0, "any single cflib call")
    link_timeout_s: float = bounded(1.0, 0.05, 60.0, "nothing received this long: link lost")
    ping_period_s: float = bounded(0.1, 0.005, 10.0, "echo pings for the clock sync")
    link_budget_B_s: float = bounded(5900.0, 100.0, 1e7, "downlink budget (thesis Table 7.2)")
    unlock_setpoints: int = bounded(3, 1, 100, "thrust-0 setpoints sent at start (thrust lock)")
    queue_size: int = bounded(100_000, 1, 10_000_000, "oldest telemetry dropped beyond it")
    clock_sync: ClockSyncOptions = bounded(ClockSyncOptions())


def call_with_timeout(fn: Callable[..., T], timeout_s: float, what: str, *args: Any) -> T:
    """Run ``fn(*args)`` in a daemon thread; LinkError if it has not returned in time."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(*args)
        except BaseException as exc:  # re-raised in the caller
            box["error"] = exc

    thread = threading.Thread(target=target, name=f"cflib:{what}", daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise LinkError(f"cflib {what} did not return within {timeout_s} s; is the link up?")
    if "error" in box:
        err = box["error"]
        if isinstance(err, LinkError):
            raise err
        raise LinkError(f"cflib {what} failed: {err}") from err
    return box.get("value")  # type: ignore[return-value]


def log_block_bytes_per_s(payload_b: int, period_ms: int) -> float:
    """Downlink bytes per second of one log block (CRTP packet bytes, as the peer counts)."""
    if period_ms <= 0:
        return 0.0
    return (LOG_PACKET_OVERHEAD_B + payload_b) * 1000.0 / period_ms


def requested_downlink_B_s(options: CflibOptions) -> float:
    return (
        log_block_bytes_per_s(FLOAT_B * len(ATTITUDE_VARS), options.attitude_period_ms)
        + log_block_bytes_per_s(FLOAT_B * len(IMU_VARS), options.imu_period_ms)
        + log_block_bytes_per_s(BATTERY_VAR_BYTES, options.battery_period_ms)
        + log_block_bytes_per_s(FLOAT_B * len(BARO_VARS), options.baro_period_ms)
    )


def check_link_budget(options: CflibOptions) -> float:
    """The requested downlink in B/s; logs a warning when it exceeds the budget."""
    load = requested_downlink_B_s(options)
    if load > options.link_budget_B_s:
        logger.warning(
            "requested logging needs %.0f B/s down, over the %.0f B/s link budget: beyond it "
            "the one-way delay rises from ~6 ms to ~38 ms (thesis Table 7.2); lengthen the "
            "log periods", load, options.link_budget_B_s,
        )
    return load


def quat_from_logged_euler(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """q_WtoB (w, x, y, z) from ``stabilizer.roll/pitch/yaw`` (ZYX; the logged pitch is
    legacy-inverted, +nose up, so the right-handed pitch is its negative)."""
    return np.array(
        quat_from_rpy(math.radians(roll_deg), -math.radians(pitch_deg), math.radians(yaw_deg))
    )


class CflibVehicle:
    """A Crazyflie through cflib, implementing the Vehicle port on the host clock."""

    def __init__(
        self,
        uri: str,
        options: CflibOptions | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.uri = uri
        self.options = options or CflibOptions()
        for name in ("attitude_period_ms", "imu_period_ms", "battery_period_ms",
                     "baro_period_ms"):
            period = getattr(self.options, name)
            if period % 10:
                raise ValueError(f"CflibOptions.{name} = {period}: log periods are in 10 ms steps")
        self._clock = clock
        self._queue: queue.Queue[object] = queue.Queue(self.options.queue_size)
        self.sync = ClockSync(self.options.clock_sync)
        self._sync_lock = threading.Lock()
        self._fully_connected = threading.Event()
        self._stop = threading.Event()
        self._link_error: LinkError | None = None
        self._closing = False
        self._expect_disconnect = False
        self._last_rx: float | None = None
        self._ping_thread: threading.Thread | None = None
        self._log_configs: list[Any] = []
        self.connect_time_s: float | None = None
        self.downlink_B_s = check_link_budget(self.options)
        self.counts = {"attitude": 0, "imu": 0, "battery": 0, "baro": 0, "dropped": 0}
        self.cf: Any = None

    # -- life cycle ----------------------------------------------------------------------
    def connect(self) -> CflibVehicle:
        crtp = require("cflib.crtp", "cflib", "the Crazyflie link")
        from cflib.crazyflie import Crazyflie

        if not crtp.CLASSES:
            crtp.init_drivers()
        cache = Path(self.options.cache_dir).expanduser()
        cache.mkdir(parents=True, exist_ok=True)
        cf = Crazyflie(rw_cache=str(cache))
        self.cf = cf
        failure: dict[str, str] = {}
        cf.fully_connected.add_callback(lambda uri: self._fully_connected.set())

        def failed(uri: str, msg: str) -> None:
            failure["msg"] = msg
            self._fully_connected.set()

        cf.connection_failed.add_callback(failed)
        cf.connection_lost.add_callback(self._on_connection_lost)
        cf.disconnected.add_callback(self._on_disconnected)
        cf.packet_received.add_callback(self._on_packet)
        t0 = self._clock()
        call_with_timeout(cf.open_link, self.options.call_timeout_s, "open_link", self.uri)
        if not self._fully_connected.wait(self.options.connect_timeout_s) or failure:
            why = failure.get("msg", f"no answer within {self.options.connect_timeout_s} s")
            self._abandon()
            raise LinkError(
                f"cannot connect to {self.uri}: {why.strip()}. Is the Crazyflie on and in "
                "range, or `nanoflie serve` running on that port?"
            )
        self.connect_time_s = self._clock() - t0
        cf.add_header_callback(self._on_echo, 15, 0)
        self._last_rx = self._clock()
        self._ping_thread = threading.Thread(target=self._ping_loop, name="CflibPing", daemon=True)
        self._ping_thread.start()
        try:
            self._start_logging()
            for _ in range(self.options.unlock_setpoints):
                self._send(0.0, 0.0, 0.0, 0)
        except LinkError:
            self.close()
            raise
        logger.info("connected to %s in %.2f s; logging %.0f B/s", self.uri,
                    self.connect_time_s, self.downlink_B_s)
        return self

    def close(self) -> None:
        """Stop the motors (thrust 0), stop logging, close the link; never blocks long."""
        if self._closing:
            return
        self._closing = True
        self._stop.set()
        cf = self.cf
        if cf is not None and self._link_error is None:
            t = self.options.call_timeout_s
            try:
                call_with_timeout(cf.commander.send_setpoint, t, "send_setpoint", 0, 0, 0, 0)
                for conf in self._log_configs:
                    call_with_timeout(conf.stop, t, "LogConfig.stop")
            except LinkError as exc:
                logger.warning("while closing %s: %s", self.uri, exc)
        self._abandon()
        if self._ping_thread is not None:
            self._ping_thread.join(self.options.ping_period_s * 2 + 0.5)
            self._ping_thread = None

    def _abandon(self) -> None:
        cf = self.cf
        if cf is None:
            return
        self._expect_disconnect = True
        try:
            call_with_timeout(cf.close_link, self.options.call_timeout_s, "close_link")
        except LinkError as exc:
            logger.warning("%s", exc)

    def __enter__(self) -> CflibVehicle:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the Vehicle port ----------------------------------------------------------------
    def send_setpoint(self, setpoint: Setpoint) -> None:
        """Send in cflib's user convention (cflib negates pitch on the wire)."""
        if self._link_error is not None:
            raise self._link_error
        thrust = int(min(max(setpoint.thrust, 0), 0xFFFF))
        self._send(setpoint.roll_deg, setpoint.pitch_deg, setpoint.yawrate_deg_s, thrust)

    def telemetry(self) -> list[object]:
        """Telemetry that arrived since the last call, oldest first; LinkError once the link
        is lost and everything received before has been handed out."""
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                break
        if not out and self._link_error is not None:
            raise self._link_error
        return out

    def __iter__(self) -> Iterator[object]:
        """Block for telemetry, like cflib's SyncLogger; ends with LinkError on link loss."""
        while True:
            try:
                yield self._queue.get(timeout=self.options.link_timeout_s)
            except queue.Empty:
                if self._link_error is not None:
                    raise self._link_error from None
                if self._stop.is_set():
                    return

    @property
    def link_error(self) -> LinkError | None:
        return self._link_error

    def clock_estimate(self) -> ClockEstimate:
        with self._sync_lock:
            return self.sync.estimate()

    # -- internals -----------------------------------------------------------------------
    def _send(self, roll: float, pitch: float, yawrate: float, thrust: int) -> None:
        try:
            self.cf.commander.send_setpoint(roll, pitch, yawrate, thrust)
        except Exception as exc:  # a closed link raises inside cflib
            self._fail(f"sending a setpoint failed: {exc}")
            raise self._link_error from exc  # type: ignore[misc]

    def _start_logging(self) -> None:
        from cflib.crazyflie.log import LogConfig

        o = self.options
        blocks = (
            ("attitude", ATTITUDE_VARS, o.attitude_period_ms, self._on_attitude),
            ("imu", IMU_VARS, o.imu_period_ms, self._on_imu),
            ("battery", BATTERY_VARS, o.battery_period_ms, self._on_battery),
            ("baro", BARO_VARS, o.baro_period_ms, self._on_baro),
        )
        for name, variables, period, handler in blocks:
            if period <= 0:
                continue
            conf = LogConfig(f"nanoflie_{name}", period)
            for var in variables:
                conf.add_variable(var)
            started = threading.Event()
            errors: list[str] = []
            conf.data_received_cb.add_callback(self._guard(handler))
            conf.started_cb.add_callback(lambda c, ok, ev=started: ok and ev.set())
            conf.error_cb.add_callback(
                lambda c, msg, ev=started, e=errors: (e.append(msg), ev.set())
            )
            call_with_timeout(self.cf.log.add_config, o.call_timeout_s, "log.add_config", conf)
            call_with_timeout(conf.start, o.call_timeout_s, "LogConfig.start")
            if not started.wait(o.call_timeout_s) or errors:
                why = errors[0] if errors else f"no reply within {o.call_timeout_s} s"
                raise LinkError(f"log block {name!r} on {self.uri} did not start: {why}")
            self._log_configs.append(conf)

    def _guard(self, handler: Callable[[int, dict], None]) -> Callable[[int, dict, Any], None]:
        def cb(timestamp: int, data: dict, conf: Any) -> None:
            try:
                handler(timestamp, data)
            except Exception:  # a bad packet must not kill cflib's incoming thread
                logger.exception("telemetry handler failed on %s", data)

        return cb

    def _host_time(self, stamp_ms: int) -> float:
        with self._sync_lock:
            return self.sync.stamp(stamp_ms, self._clock())

    def _put(self, kind: str, msg: object) -> None:
        if self._queue.full():
            self._queue.get_nowait()
            self.counts["dropped"] += 1
        self._queue.put_nowait(msg)
        self.counts[kind] += 1

    def _on_attitude(self, stamp_ms: int, d: dict) -> None:
        t = self._host_time(stamp_ms)
        r, p, y = (float(d[k]) for k in ATTITUDE_VARS)
        self._put("attitude", Attitude(t, quat_from_logged_euler(r, p, y), r, p, y))

    def _on_imu(self, stamp_ms: int, d: dict) -> None:
        t = self._host_time(stamp_ms)
        gyro = np.radians([float(d[k]) for k in IMU_VARS[:3]])
        acc = np.array([float(d[k]) for k in IMU_VARS[3:]]) * GRAVITY_M_S2
        self._put("imu", ImuSample(t, gyro, acc))

    def _on_battery(self, stamp_ms: int, d: dict) -> None:
        t = self._host_time(stamp_ms)
        soc = float(d["pm.batteryLevel"]) / 100.0
        self._put("battery", Battery(t, float(d["pm.vbat"]), soc, float("nan")))

    def _on_baro(self, stamp_ms: int, d: dict) -> None:
        t = self._host_time(stamp_ms)
        self._put("baro", Baro(t, float(d["baro.pressure"]) * 100.0, float(d["baro.temp"]),
                               float(d["baro.asl"])))

    def _on_packet(self, pk: Any) -> None:
        self._last_rx = self._clock()

    def _on_echo(self, pk: Any) -> None:
        data = bytes(pk.data)
        if len(data) != 9 or data[0] != PING_MARK:
            return  # cflib's own latency pings, or someone else's echo
        (t_send,) = struct.unpack("<d", data[1:])
        with self._sync_lock:
            self.sync.add_ping(t_send, self._clock())

    def _ping_loop(self) -> None:
        from cflib.crtp.crtpstack import CRTPPacket

        o = self.options
        while not self._stop.wait(o.ping_period_s):
            last = self._last_rx
            if last is not None and self._clock() - last > o.link_timeout_s:
                self._fail(f"nothing received for {o.link_timeout_s} s")
                self._abandon()
                return
            pk = CRTPPacket()
            pk.set_header(15, 0)
            pk.data = struct.pack("<Bd", PING_MARK, self._clock())
            try:
                self.cf.send_packet(pk)
            except Exception as exc:  # the link went away under us
                self._fail(f"ping failed: {exc}")
                return

    def _on_connection_lost(self, uri: str, msg: str) -> None:
        self._fail(f"connection lost: {msg.strip().splitlines()[0] if msg.strip() else msg}")

    def _on_disconnected(self, uri: str) -> None:
        if not (self._closing or self._expect_disconnect):
            self._fail("disconnected")

    def _fail(self, why: str) -> None:
        if self._link_error is not None or self._closing:
            return
        self._link_error = LinkError(
            f"link to {self.uri} lost ({why}); the Crazyflie's watchdog levels it after 0.5 s "
            "and stops the motors after 2 s. Reconnect with a new CflibVehicle."
        )
        logger.error("%s", self._link_error)
        self._stop.set()
