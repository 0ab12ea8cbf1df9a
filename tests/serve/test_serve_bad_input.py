"""Contract: one datagram must not kill or hang ``nanoflie serve`` (issue 28).

A ``serve_cf2`` server on the wall clock takes the failing inputs of the issue: the exact
repro datagrams (a NaN and an infinite yaw rate), every setpoint, high-level and
localization shape with NaN, inf and 1e38 in each float field, cflib's
``send_hover_setpoint(0, 0, nan, 0.3)``, a NaN external position fed to the Kalman filter,
and a seeded random fuzz. After each, the server still steps, still answers, its state
estimate and setpoint stay finite, and nothing raised in its threads. Assertions are on
outcomes, never on how fast the loaded machine ran them.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time

import numpy as np
import pytest
from hil_common import served, within

from nanoflie.crtp.cf2_bridge import find_stack
from nanoflie.firmware.cf2.guard import setpoint_nonfinite
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.system

REPRO_NAN = bytes.fromhex("7c080000000000000000000000000000c07f")  # velocity world, yaw NaN
REPRO_INF = bytes.fromhex("7c080000000000000000000000000000807f")  # ... yaw rate +inf
BAD = (math.nan, math.inf, -math.inf, 1e38, -1e38)
FOUR_F_TYPES = (1, 2, 4, 5, 7, 8, 9, 10)  # generic setpoints of four floats


@pytest.fixture(scope="module")
def srv():
    with served(load_scenario("serve_cf2")) as server:
        if find_stack(server.vehicle) is None:
            pytest.skip("the cf2 vehicle has no onboard Cf2Stack")
        yield server


def _locked(srv, fn, timeout_s: float = 5.0):
    """``fn()`` under the server's lock; fails (does not hang) if the lock is held too long."""
    assert srv.lock.acquire(timeout=timeout_s), "the server's lock is held: a hang"
    try:
        return fn()
    finally:
        srv.lock.release()


def _echo(port: int, timeout_s: float = 5.0) -> bytes:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout_s)
        s.sendto(b"\xfcalive", ("127.0.0.1", port))
        return s.recv(64)


def assert_alive(srv) -> None:
    """The peer answers, the loop steps, and the firmware's state is finite."""
    assert _echo(srv.peer.port) == b"\xfcalive"
    t0 = _locked(srv, lambda: srv.vehicle.t)
    deadline = time.monotonic() + 10.0
    while _locked(srv, lambda: srv.vehicle.t) <= t0 + 0.05:
        assert time.monotonic() < deadline, "the simulation stopped stepping"
        time.sleep(0.02)
    stack = find_stack(srv.vehicle)

    def check():
        s = stack.state
        values = (s.position.x, s.position.y, s.position.z, s.velocity.x, s.velocity.y,
                  s.velocity.z, s.attitude.roll, s.attitude.pitch, s.attitude.yaw)
        assert all(math.isfinite(v) for v in values), values
        assert setpoint_nonfinite(stack.commander.setpoint) is None
        assert all(math.isfinite(float(v)) for v in stack.controller.attitude_desired.__dict__
                   .values()), stack.controller.attitude_desired
        assert not stack.faults and not srv.faults, (stack.faults, srv.faults)

    _locked(srv, check)


_SOCKS: dict[str, socket.socket] = {}


def _send(port: int, datagrams) -> None:
    """From one address for the whole module (it commands the vehicle), then an echo: when
    it comes back, everything before it was handled."""
    s = _SOCKS.get("tool")
    if s is None:
        s = _SOCKS["tool"] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(5.0)
    datagrams = list(datagrams)
    for i in range(0, len(datagrams), 32):  # in chunks: a burst would overflow the socket
        for d in datagrams[i : i + 32]:
            s.sendto(d, ("127.0.0.1", port))
        s.sendto(b"\xfcdone", ("127.0.0.1", port))
        while s.recv(64) != b"\xfcdone":  # replies to the datagrams come first
            pass


def test_the_repro_datagrams_neither_kill_nor_hang_serve(srv):
    before = srv.peer.stats().errors.get("nonfinite", 0)
    _send(srv.peer.port, [REPRO_NAN, REPRO_INF])
    assert_alive(srv)
    assert srv.peer.stats().errors["nonfinite"] == before + 2


def test_a_huge_finite_yaw_rate_does_not_hang_cap_angle(srv):
    """1e38 deg/s is finite, so it reaches the controller as the C would take it; the C's
    ``capAngle`` would loop forever on the yaw it integrates."""
    payload = struct.pack("<Bffff", 8, 0.0, 0.0, 0.0, 1e38)
    _send(srv.peer.port, [bytes((0x7C,)) + payload] * 5)
    time.sleep(0.1)
    assert_alive(srv)
    _send(srv.peer.port, [bytes((0x7C, 0))])  # stop setpoint


HL_SHAPES = [  # takeoff 2, go to 2, spiral, takeoff with velocity
    ("<BBff?f", (7, 0, 0.5, 0.0, False, 2.0)),
    ("<BBBBfffff", (12, 0, 0, 0, 0.0, 0.0, 0.5, 0.0, 2.0)),
    ("<BBBBfffff", (11, 0, 0, 0, 1.0, 0.1, 0.1, 0.0, 2.0)),
    ("<BBf?f?f", (9, 0, 0.5, True, 0.0, False, 0.5)),
]


def _with_bad(header: bytes, fmt: str, values: tuple) -> list[tuple[bytes, bool]]:
    """``values`` packed once per float field and bad value: (datagram, non-finite?)."""
    out = []
    for i, v in enumerate(values):
        if isinstance(v, float):
            for bad in BAD:
                vals = list(values)
                vals[i] = bad
                out.append((header + struct.pack(fmt, *vals), not math.isfinite(bad)))
    return out


def _shapes() -> list[tuple[bytes, bool]]:
    """Every float field of every setpoint, high-level and localization shape, bad."""
    out = []
    for kind in FOUR_F_TYPES:
        out += _with_bad(bytes((0x7C, kind)), "<ffff", (0.0, 0.0, 0.0, 0.3))
    out += _with_bad(bytes((0x7C, 11)), "<fffHB", (0.0, 0.0, 0.0, 20000, 0))  # manual
    out += _with_bad(bytes((0x30,)), "<fffH", (0.0, 0.0, 0.0, 0))  # RPYT
    for fmt, values in HL_SHAPES:
        out += _with_bad(bytes((0x8C,)), fmt, values)
    out += _with_bad(bytes((0x6C,)), "<fff", (0.0, 0.0, 0.0))  # extpos
    out += _with_bad(bytes((0x6D, 8)), "<7f", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))  # extpose
    return out


def test_every_shape_with_nan_inf_and_1e38_in_each_float(srv):
    shapes = _shapes()
    before = srv.peer.stats().errors.get("nonfinite", 0)
    _send(srv.peer.port, [d for d, _ in shapes] + [bytes((0x7C, 0)), bytes((0x8C, 3, 0))])
    assert_alive(srv)
    stats = srv.peer.stats()
    assert stats.errors["nonfinite"] - before == sum(bad for _, bad in shapes)  # each refused
    assert "handler_exception" not in stats.errors and "loop_exception" not in stats.errors


def test_cflib_hover_setpoint_with_a_nan_yaw_rate(srv, tmp_path):
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    text: list[str] = []
    cf = Crazyflie(rw_cache=str(tmp_path))
    cf.console.receivedChar.add_callback(text.append)
    scf = SyncCrazyflie(srv.uri, cf=cf)
    within(10.0, scf.open_link)
    before = srv.peer.stats().errors.get("nonfinite", 0)
    time.sleep(0.6)  # the raw tool of the tests before has gone quiet: cflib may command
    try:
        cf.commander.send_hover_setpoint(0, 0, math.nan, 0.3)
        time.sleep(0.5)
        assert_alive(srv)
        assert srv.peer.stats().errors["nonfinite"] == before + 1
    finally:
        within(5.0, scf.close_link)
    assert "refused a hover setpoint: attitudeRate.yaw is nan" in "".join(text)


def test_a_nan_extpos_does_not_poison_the_kalman_estimate(srv):
    stack = find_stack(srv.vehicle)
    _locked(srv, lambda: setattr(stack, "estimator_param", 2))
    truth = _locked(srv, lambda: srv.vehicle.truth().p_BinW.copy())
    good = bytes((0x6C,)) + struct.pack("<fff", *truth)
    _send(srv.peer.port, [good] * 20)
    time.sleep(0.2)
    _send(srv.peer.port, [bytes((0x6C,)) + struct.pack("<fff", math.nan, 0.0, 0.0)])
    _send(srv.peer.port, [good] * 20)
    time.sleep(0.2)
    assert_alive(srv)
    p = _locked(srv, lambda: (stack.state.position.x, stack.state.position.z))
    assert abs(p[0] - truth[0]) < 0.2 and abs(p[1] - truth[2]) < 0.2, (p, truth)
    assert np.isfinite(_locked(srv, lambda: stack.kalman.core.S.copy())).all()
    assert srv.peer.stats().errors["nonfinite"] >= 1
    _locked(srv, lambda: setattr(stack, "estimator_param", 1))


def test_a_nan_x_position_setpoint_is_refused(srv):
    stack = find_stack(srv.vehicle)
    _send(srv.peer.port, [bytes((0x7C, 7)) + struct.pack("<ffff", math.nan, 0.0, 0.5, 0.0)])
    assert_alive(srv)
    sp = _locked(srv, lambda: stack.commander.setpoint)
    assert math.isfinite(sp.position.x)
    _send(srv.peer.port, [bytes((0x7C, 0))])


def _fuzz_datagrams(rng: np.random.Generator, n: int) -> list[bytes]:
    specials = np.array([math.nan, math.inf, -math.inf, 1e38, -1e38], dtype=np.float32)
    out = []
    for _ in range(n):
        port, channel = int(rng.integers(0, 16)), int(rng.integers(0, 4))
        if port == 15 and channel == 1:
            channel = 0  # not the handshake: the fuzzer would own the console
        size = int(rng.integers(0, 31))
        body = bytearray(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        for k in range(1, size - 3, 4):  # floats at every offset a struct might put them
            if rng.random() < 0.3:
                body[k:k + 4] = specials[rng.integers(0, 5)].tobytes()
        out.append(bytes(((port << 4) | 0x0C | channel,)) + bytes(body))
    return out


def test_seeded_random_fuzz_then_a_fresh_cflib_connects(srv, tmp_path):
    """A few seconds of random datagrams on every port and channel, floats drawn from NaN,
    +-inf, +-1e38 and random bytes; then the server answers and cflib loads its params."""
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    rng = np.random.default_rng(28)
    sent = 0
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        batch = _fuzz_datagrams(rng, 200)
        _send(srv.peer.port, batch)
        sent += len(batch)
    _send(srv.peer.port, [bytes((0x7C, 0)), bytes((0x93, 0x02))])  # stop; recover
    assert_alive(srv)
    stats = srv.peer.stats()
    assert "handler_exception" not in stats.errors and "loop_exception" not in stats.errors
    scf = SyncCrazyflie(srv.uri, cf=Crazyflie(rw_cache=str(tmp_path)))
    within(20.0, scf.open_link)
    within(20.0, scf.wait_for_params)
    within(5.0, scf.close_link)
    print(f"fuzz: {sent} datagrams survived")
    assert sent >= 200


def test_a_raising_tick_stops_the_motors_not_the_server(srv):
    """The process guard: an exception inside the stabilizer (a port bug) is a fault."""
    stack = find_stack(srv.vehicle)
    boom = threading.Event()
    original = stack.controller.update

    def update(*args):
        if not boom.is_set():
            boom.set()
            raise ZeroDivisionError("injected")
        return original(*args)

    _locked(srv, lambda: setattr(stack.controller, "update", update))
    try:
        deadline = time.monotonic() + 10.0
        while not boom.is_set():
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert _echo(srv.peer.port) == b"\xfcalive"
        assert _locked(srv, lambda: dict(stack.faults)) == {"ZeroDivisionError": 1}
    finally:
        _locked(srv, lambda: (delattr(stack.controller, "update"), stack.faults.clear()))
    assert_alive(srv)
