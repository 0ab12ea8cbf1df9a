"""The side-stream ports and wire formats of nanoflie serve (nanoflie.wire.side_streams)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from nanoflie.wire.side_streams import (
    BARO_FORMAT,
    DEPTH_FLOAT32_M,
    DEPTH_HEADER,
    DEPTH_UINT16_MM,
    PGM_BLOCK,
    PORT_OFFSETS,
    DepthFrameParser,
    decode_ground_baro,
    encode_depth_frame,
    encode_ground_baro,
    encode_pgm_frame,
    side_ports,
    video_url,
)

pytestmark = pytest.mark.unit


def test_side_ports_follow_the_table():
    ports = side_ports(19850)
    assert ports["mocap"] == 19950 and ports["truth"] == 20050 and ports["baro"] == 20350
    assert set(ports) == set(PORT_OFFSETS)
    assert len(set(ports.values())) == len(ports)
    assert set(side_ports(0).values()) == {0}  # port 0: every stream on a free port
    assert video_url("127.0.0.1", 20150) == "http://127.0.0.1:20150/video.pgm"
    with pytest.raises(ValueError, match="allowed"):
        video_url("127.0.0.1", 1, "h264")


def test_a_hundred_adjacent_servers_use_disjoint_ports():
    """A swarm on consecutive CRTP ports (cflib scans 19850, 19851, ...): no port is shared."""
    used: list[int] = []
    for port in range(19850, 19950):
        used += [port, *side_ports(port).values()]
    assert len(set(used)) == len(used)
    assert side_ports(19850)["truth"] != 19851 + PORT_OFFSETS["mocap"]  # the old +101 clash


def test_pgm_frames_end_on_block_boundaries_and_decode_exactly():
    img = np.random.default_rng(0).integers(0, 256, (576, 720), dtype=np.uint8)
    data = encode_pgm_frame(img)
    assert len(data) % PGM_BLOCK == 0
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(back, img)


def _depth(seed: int = 0) -> np.ndarray:
    z = np.random.default_rng(seed).uniform(0.8, 4.0, (48, 64)).astype(np.float32)
    z[3:9, 5:20] = np.nan
    return z


@pytest.mark.parametrize("dtype", [DEPTH_UINT16_MM, DEPTH_FLOAT32_M])
def test_depth_frame_round_trip(dtype):
    z = _depth()
    data = encode_depth_frame(7, 1.25, 1e9, z, dtype)
    [p] = DepthFrameParser().feed(data)
    assert (p.seq, p.t, p.t_unix) == (7, 1.25, 1e9)
    assert p.depth_m.dtype == np.float32 and p.depth_m.shape == z.shape
    np.testing.assert_array_equal(np.isnan(p.depth_m), np.isnan(z))
    tol = 0.0005 + 1e-6 if dtype == DEPTH_UINT16_MM else 0.0
    np.testing.assert_allclose(p.depth_m, z, atol=tol, equal_nan=True)


def test_parser_reassembles_split_frames_and_skips_garbage():
    frames = [encode_depth_frame(i, 0.1 * i, 0.0, _depth(i)) for i in range(3)]
    corrupt = bytearray(frames[1])
    corrupt[DEPTH_HEADER.size + 10] ^= 0xFF  # payload damaged: CRC mismatch
    bad_header = bytearray(frames[2])
    bad_header[28:32] = b"\xff\xff\xff\xff"  # height and width 65535: not a frame
    stream = (
        b"garbage NF"
        + frames[0]
        + b"\x00NFD"
        + bytes(corrupt)
        + bytes(bad_header)
        + b"xyz" * 100
        + frames[2]
        + frames[1][:1000]
    )
    parser = DepthFrameParser()
    got = []
    for i in range(0, len(stream), 997):  # odd-sized chunks, as TCP delivers them
        got += parser.feed(stream[i : i + 997])
    assert [p.seq for p in got] == [0, 2]
    assert parser.counts["crc_errors"] == 1
    assert parser.counts["resyncs"] == 2  # runs of bad bytes: before frame 0, after it
    assert parser.pending_bytes > 0  # the truncated last frame waits
    parser.reset()
    assert parser.pending_bytes == 0
    one = DepthFrameParser()
    assert [p.seq for b in frames[0] for p in one.feed(bytes([b]))] == [0]  # byte by byte


def test_parser_drops_an_overfull_buffer():
    parser = DepthFrameParser(max_buffer=1000)
    head = encode_depth_frame(0, 0.0, 0.0, _depth())[: DEPTH_HEADER.size]
    assert parser.feed(head + b"\x00" * 2000) == []
    assert parser.pending_bytes == 0 and parser.counts["resyncs"] == 1


def test_ground_baro_datagrams():
    data = encode_ground_baro(3, 2.5, 1e9, 101325.0, 22.0)
    assert len(data) == BARO_FORMAT.size
    s = decode_ground_baro(data)
    assert (s.seq, s.t, s.pressure_pa, s.temperature_c) == (3, 2.5, 101325.0, 22.0)
    for bad in (data[:-1], b"XXXX" + data[4:], encode_ground_baro(0, 0, 0, float("nan"), 20.0)):
        with pytest.raises(ValueError):
            decode_ground_baro(bad)
