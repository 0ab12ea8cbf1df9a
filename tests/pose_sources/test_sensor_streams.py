"""nanoflie serve's sensor streams, read by the hardware readers (nanoflie.hardware.stream_readers).

A served hover_vislam streams PAL video (lossless PGM and MJPEG over HTTP, opened by
cv2.VideoCapture) and the ground barometer; a served hover_kinect streams depth over TCP. The
vehicle rests on the floor (no client flies it), so a direct render of the same scene at rest
is what the streams must carry. Bad input from a fake peer is counted and skipped.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from nanoflie.hardware.camera import VideoCaptureOptions
from nanoflie.hardware.stream_readers import (
    DepthNetStream,
    GroundBaroStream,
    MocapPoseStream,
    NetStreamOptions,
    VideoFrameStream,
)
from nanoflie.scenario import load_scenario
from nanoflie.serve.server import SimServer, build_vehicle
from nanoflie.wire.side_streams import encode_depth_frame, encode_ground_baro

pytestmark = pytest.mark.system

REST_S = 1.0  # the vehicle has settled on the floor by then


def _serve(sc):
    server = SimServer(sc, port=0).start()
    stop = threading.Event()
    th = threading.Thread(target=server.run, args=(stop,), daemon=True)
    th.start()
    return server, stop, th


def _collect(stream, n: int, timeout_s: float) -> list:
    """Poll until ``n`` messages or ``timeout_s`` (every test stays bounded in time)."""
    out: list = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out += stream.poll(0.0)
        time.sleep(0.005)
    return out


@pytest.fixture(scope="module")
def served_vislam():
    sc = load_scenario("hover_vislam", ["pose_source.vislam.camera.artefacts=false"])
    server, stop, th = _serve(sc)
    yield sc, server
    stop.set()
    th.join(10.0)
    server.close()


@pytest.fixture(scope="module")
def direct_pal(served_vislam):
    """The clean PAL frame of the scene at rest, rendered here."""
    from nanoflie.sim.sensors.pal import PalCamera

    sc, _ = served_vislam
    v, rngs = build_vehicle(sc)
    v.step_until(REST_S)
    vo = sc.pose_source.vislam
    with PalCamera(v.world.model, vo.camera_name, vo.camera, rngs.camera) as cam:
        a = cam.render_field(v.data, cam.options.older_parity)
        b = cam.render_field(v.data, 1 - cam.options.older_parity)
        frame = cam.compose(a, b, t_capture=REST_S, thrust_frac=0.0, vbat_v=4.0, seq=0)
    return frame.image


# the resting vehicle jitters by micrometres on its contacts: 0.07 to 0.14 DN from frame to frame
@pytest.mark.parametrize("kind, mean_tol, p99_tol", [("video", 0.3, 4), ("video_mjpeg", 2.0, 12)])
def test_served_video_opens_in_videocapture_and_matches_a_direct_render(
    served_vislam, direct_pal, kind, mean_tol, p99_tol
):
    _, server = served_vislam
    deadline = time.monotonic() + 10.0
    while server.vehicle.t < REST_S and time.monotonic() < deadline:
        time.sleep(0.02)
    url = server.sensors.addresses()[kind]
    opts = VideoCaptureOptions(open_timeout_s=10.0)
    t_open = time.monotonic()
    with VideoFrameStream(url, options=opts) as stream:
        stream.t0 = t_open
        frames = _collect(stream, 6, 20.0)
    assert len(frames) >= 4, f"{len(frames)} frames in 20 s; {server.stats().sensors}"
    for f in frames:
        assert f.image.shape == (576, 720) and f.image.dtype == np.uint8
        assert f.t_receive - f.t_capture == pytest.approx(opts.input_lag_s)
        assert f.t_receive >= 0.0  # flight time: after the origin
    t = [f.t_capture for f in frames]
    assert all(b > a for a, b in zip(t, t[1:], strict=False))
    diff = np.abs(frames[-1].image.astype(int) - direct_pal.astype(int))
    assert diff.mean() < mean_tol, f"mean |served - direct| {diff.mean():.3f} DN"
    assert np.percentile(diff, 99) <= p99_tol


def test_served_ground_baro_and_mocap_arrive_in_flight_time(served_vislam):
    sc, server = served_vislam
    baro_host, baro_port = server.sensors.baro.address
    t0 = time.monotonic()
    with (
        GroundBaroStream((baro_host, baro_port), t0=t0) as baro,
        MocapPoseStream(server.mocap_address, t0=t0) as mocap,
    ):
        samples = _collect(baro, 15, 15.0)
        poses = _collect(mocap, 30, 15.0)
    assert len(samples) >= 15 and len(poses) >= 30
    t = [s.t for s in samples]
    assert all(b > a for a, b in zip(t, t[1:], strict=False))
    assert all(9e4 < s.pressure_pa < 1.1e5 and abs(s.asl_m) < 50.0 for s in samples)
    assert all(p.t <= p.t_receive + 1e-6 and p.t_receive >= 0.0 for p in poses)
    p0 = np.asarray(sc.world.start_p[:2])
    assert np.linalg.norm(poses[-1].p_BinW[:2] - p0) < 0.05
    assert baro.counts["malformed"] == 0 and mocap.counts["malformed"] == 0


def test_served_depth_matches_a_direct_render():
    from nanoflie.core.rng import RandomStreams
    from nanoflie.flight.assemble import build_vehicle as assemble_vehicle
    from nanoflie.flight.assemble import scenario_world
    from nanoflie.pose_sources import source_factory
    from nanoflie.scenario.kinect_source import kinect_rig_options
    from nanoflie.serve.sensors import KINECT_CAMERA
    from nanoflie.sim.sensors.kinect import KinectRig

    sc = load_scenario("hover_kinect", ["pose_source.kinect.add_noise=false"])
    server, stop, th = _serve(sc)
    try:
        with DepthNetStream(server.sensors.depth.address, t0=time.monotonic()) as stream:
            frames = _collect(stream, 20, 20.0)
            counts = dict(stream.counts)
    finally:
        stop.set()
        th.join(10.0)
        server.close()
    assert len(frames) >= 10, f"{len(frames)} depth frames; {server.stats().sensors}"
    assert all(f.t_receive >= f.t_capture for f in frames)
    assert counts["malformed"] == 0
    seqs = [f.seq for f in frames]
    assert seqs == sorted(seqs)
    # the same scene, rendered here
    rngs = RandomStreams.spawn(sc.seed)
    world = scenario_world(sc, source_factory(sc.pose_source.kind))
    v = assemble_vehicle(sc, world, rngs)
    v.step_until(REST_S)
    rig = KinectRig(v.world.model, KINECT_CAMERA, kinect_rig_options(sc.pose_source.kinect))
    try:
        direct = rig.render(v.data).depth_m
    finally:
        rig.close()
    served = frames[-1].depth_m
    assert served.shape == direct.shape and served.dtype == np.float32
    same_valid = np.isnan(served) == np.isnan(direct)
    assert same_valid.mean() > 0.999
    ok = same_valid & ~np.isnan(direct)
    assert np.abs(served[ok] - direct[ok]).max() <= 0.0005 + 1e-5  # uint16 mm on the wire


# -- bad input from a fake peer -------------------------------------------------------------


def test_depth_stream_counts_garbage_crc_errors_and_truncation():
    z = np.full((24, 32), 1.5, np.float32)
    good = [encode_depth_frame(i, 0.1 * i, time.time(), z) for i in range(3)]
    corrupt = bytearray(good[1])
    corrupt[-1] ^= 0xFF
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(10.0)

    def peer() -> None:
        conn, _ = listener.accept()
        with conn:
            conn.sendall(
                b"\x00garbage\xff" * 50
                + good[0]
                + bytes(corrupt)
                + b"NFDPxx"
                + good[2]
                + good[1][:50]
            )  # then the connection drops mid-frame

    th = threading.Thread(target=peer, daemon=True)
    th.start()
    with DepthNetStream(
        listener.getsockname(), t0=0.0, options=NetStreamOptions(reconnect_s=5.0)
    ) as stream:
        frames = _collect(stream, 2, 10.0)
        deadline = time.monotonic() + 5.0
        while "truncated" not in stream.counts and time.monotonic() < deadline:
            time.sleep(0.01)
        counts = dict(stream.counts)
    listener.close()
    assert [f.seq for f in frames] == [0, 2]
    assert counts["malformed"] >= 2 and counts.get("truncated") == 1


def test_ground_baro_stream_counts_bad_datagrams_and_survives_a_stall():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    with GroundBaroStream(sock.getsockname(), t0=0.0) as stream:
        _, addr = sock.recvfrom(64)  # the subscription
        good = encode_ground_baro(0, 1.0, time.time(), 101300.0, 21.5)
        for data in (
            b"junk",
            good[:-3],
            b"XXXX" + good[4:],
            struct.pack("<4sIdddd", b"NFGB", 1, 1.0, 0.0, float("nan"), 20.0),
            good,
        ):
            sock.sendto(data, addr)
        got = _collect(stream, 1, 5.0)
        time.sleep(0.3)  # the peer stalls: nothing, and no error
        assert stream.poll(0.0) == []
        counts = dict(stream.counts)
    sock.close()
    assert len(got) == 1 and got[0].pressure_pa == 101300.0
    assert counts["malformed"] == 4


def test_video_stream_skips_a_corrupt_jpeg():
    rng = np.random.default_rng(1)
    img = cv2.GaussianBlur(rng.integers(0, 256, (576, 720), dtype=np.uint8), (9, 9), 3)
    jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    parts = [jpg, b"\xff\xd8 this is not a jpeg", jpg[: len(jpg) // 3], jpg, jpg]
    done = threading.Event()

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

        def do_GET(self) -> None:  # noqa: N802
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=b")
            self.end_headers()
            for part in parts:
                self.wfile.write(
                    b"--b\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(part)
                    + part
                    + b"\r\n"
                )
                self.wfile.flush()
                time.sleep(0.05)
            done.wait(10.0)  # then stall

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=httpd.serve_forever, args=(0.05,), daemon=True).start()
    host, port = httpd.server_address[:2]
    url = f"http://{host}:{port}/video.mjpg"
    try:
        with VideoFrameStream(
            url, t0=0.0, options=VideoCaptureOptions(open_timeout_s=2.0), drop_before_origin=False
        ) as stream:
            frames = _collect(stream, 4, 10.0)
            time.sleep(0.3)
            stalled = stream.poll(0.0)
            counts = dict(stream.counts)
    finally:
        done.set()
        httpd.shutdown()
        httpd.server_close()
    # the three whole JPEGs arrive; the non-JPEG is a failed read (FFmpeg may conceal the
    # truncated one into a damaged frame, as a real digitiser's glitch would look)
    good = [f for f in frames if np.abs(f.image.astype(int) - img).mean() < 2.0]
    assert len(good) >= 3
    assert counts["malformed"] >= 1
    assert stalled == [] or all(f.image.shape == (576, 720) for f in stalled)
