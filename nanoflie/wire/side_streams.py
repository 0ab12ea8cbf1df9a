"""The side streams of ``nanoflie serve``: their ports, and the wire formats of the new ones.

Ports
-----
Every side stream sits at a fixed offset from the CRTP port (:data:`PORT_OFFSETS`;
:func:`side_ports` gives the ports for one server). Stream k sits at ``port + 100 * (k + 1)``
(:data:`PORT_STRIDE`), so up to 100 servers on adjacent CRTP ports (a swarm on 19850, 19851,
... as cflib scans them) use disjoint ports. With the default CRTP port 19850:

==========  ======  ====================================================================
stream      offset  transport and format
==========  ======  ====================================================================
mocap       +100    UDP, subscribe by sending any datagram (:mod:`nanoflie.hardware.mocap`)
truth       +200    UDP, the same format, exact pose at 100 Hz
video       +300    HTTP: ``/video.pgm`` (lossless PGM pipe) and ``/video.mjpg`` (MJPEG),
                    both opened by ``cv2.VideoCapture(url)``; see :func:`encode_pgm_frame`
depth       +400    TCP, framed depth images (below)
baro        +500    UDP, the ground reference barometer, subscribe as for mocap (below)
==========  ======  ====================================================================

Depth frames (TCP, ``port + 400``)
----------------------------------
The server sends each depth frame to every connected client as a 40-byte header and a
payload, little-endian::

    4s  magic     b"NFDP"
    B   version   1
    B   dtype     1: uint16 millimetres, 0 invalid (the Kinect's DEPTH_MM, ROS 16UC1)
                  2: float32 metres, NaN invalid (REP 118)
    H   reserved  0
    I   seq       frame counter (uint32, wraps)
    d   t         capture time, simulator seconds
    d   t_unix    capture time on the sender's wall clock (time.time())
    H   height    rows
    H   width     columns
    I   nbytes    payload length: height * width * 2 (dtype 1) or * 4 (dtype 2)
    I   crc32     zlib.crc32 of the payload

followed by ``nbytes`` of row-major pixels. A reader that meets bytes that are not a valid
header (bad magic, version, dtype, shape or length) skips to the next ``b"NFDP"``; a frame
whose CRC does not match is dropped. :class:`DepthFrameParser` does both and counts them.

Ground barometer (UDP, ``port + 500``)
--------------------------------------
The static reference barometer on the floor (thesis sec. 6.6.5). A client subscribes by
sending any datagram and renews at least every 5 s; each sample is one 40-byte datagram::

    4s  magic     b"NFGB"
    I   seq       sample counter (uint32, wraps)
    d   t         conversion time, simulator seconds
    d   t_unix    conversion time on the sender's wall clock
    d   pressure  Pa
    d   temperature  degrees C

Receivers date a sample or frame by ``t_unix`` as for mocap: its host-clock time is
``t_receive - (time.time() - t_unix)``.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

PORT_STRIDE = 100  # stream k at port + PORT_STRIDE * (k + 1): adjacent servers never collide
SIDE_STREAMS = ("mocap", "truth", "video", "depth", "baro")
PORT_OFFSETS: dict[str, int] = {name: PORT_STRIDE * (k + 1) for k, name in enumerate(SIDE_STREAMS)}

VIDEO_PATHS = {"pgm": "/video.pgm", "mjpeg": "/video.mjpg"}


def side_ports(port: int) -> dict[str, int]:
    """The side-stream ports of a server whose CRTP port is ``port`` (0: all 0, free ports)."""
    return {name: (port + off if port else 0) for name, off in PORT_OFFSETS.items()}


def video_url(host: str, port: int, kind: str = "pgm") -> str:
    """The URL that ``cv2.VideoCapture`` opens for the served video (``kind``: pgm, mjpeg)."""
    if kind not in VIDEO_PATHS:
        raise ValueError(f"video kind {kind!r}; allowed: {', '.join(VIDEO_PATHS)}")
    return f"http://{host}:{port}{VIDEO_PATHS[kind]}"


# -- video: a PGM pipe that FFmpeg reads without a frame of delay -----------------------------

PGM_BLOCK = 4096  # FFmpeg's image2pipe reads in blocks of this size


def encode_pgm_frame(image: np.ndarray) -> bytes:
    """A uint8 grey image as binary PGM, padded (in a header comment) to whole 4096-byte blocks.

    FFmpeg's ``image2pipe`` demuxer reads 4096 bytes at a time, so a frame that ends inside
    a block waits for the next frame's first bytes (one frame period of delay). The comment
    makes every frame end on a block boundary.
    """
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 2:
        raise ValueError(f"PGM frames are (H, W) uint8 grey, got shape {img.shape}")
    h, w = img.shape
    tail = b"\n%d %d\n255\n" % (w, h)
    fixed = 3 + 1 + len(tail)  # b"P5\n" b"#" ... tail
    pad = (-(fixed + img.size)) % PGM_BLOCK
    return b"P5\n#" + b" " * pad + tail + img.tobytes()


# -- depth ------------------------------------------------------------------------------------

DEPTH_MAGIC = b"NFDP"
DEPTH_VERSION = 1
DEPTH_HEADER = struct.Struct("<4sBBHIddHHII")
DEPTH_UINT16_MM = 1
DEPTH_FLOAT32_M = 2
_DTYPES = {DEPTH_UINT16_MM: np.dtype("<u2"), DEPTH_FLOAT32_M: np.dtype("<f4")}
MAX_DEPTH_SIDE = 4096


@dataclass(frozen=True, slots=True)
class DepthPacket:
    """One decoded depth frame: ``depth_m`` float32 metres, NaN invalid."""

    seq: int
    t: float
    t_unix: float
    depth_m: np.ndarray


def encode_depth_frame(
    seq: int, t: float, t_unix: float, depth_m: np.ndarray, dtype: int = DEPTH_UINT16_MM
) -> bytes:
    """Header and payload of one depth frame (float32 metres in, NaN invalid)."""
    z = np.asarray(depth_m, dtype=np.float32)
    if z.ndim != 2 or not (0 < z.shape[0] <= MAX_DEPTH_SIDE and 0 < z.shape[1] <= MAX_DEPTH_SIDE):
        raise ValueError(f"depth frames are (H, W), sides up to {MAX_DEPTH_SIDE}; got {z.shape}")
    if dtype == DEPTH_UINT16_MM:
        mm = np.rint(np.nan_to_num(z, nan=0.0) * 1000.0)
        payload = np.clip(mm, 0, 65535).astype("<u2").tobytes()
    elif dtype == DEPTH_FLOAT32_M:
        payload = z.astype("<f4").tobytes()
    else:
        raise ValueError(f"depth dtype {dtype}; allowed: {sorted(_DTYPES)}")
    head = DEPTH_HEADER.pack(
        DEPTH_MAGIC,
        DEPTH_VERSION,
        dtype,
        0,
        seq & 0xFFFFFFFF,
        t,
        t_unix,
        z.shape[0],
        z.shape[1],
        len(payload),
        zlib.crc32(payload),
    )
    return head + payload


def _payload_to_m(payload: bytes, dtype: int, shape: tuple[int, int]) -> np.ndarray:
    a = np.frombuffer(payload, dtype=_DTYPES[dtype]).reshape(shape)
    if dtype == DEPTH_UINT16_MM:
        z = a.astype(np.float32) / np.float32(1000.0)
        z[a == 0] = np.nan
        return z
    return a.astype(np.float32)


class DepthFrameParser:
    """Reassembles depth frames from a TCP byte stream; skips and counts what is not one.

    ``counts``: ``frames`` decoded, ``resyncs`` (bytes skipped to the next magic: garbage or a
    bad header), ``crc_errors`` (a frame whose payload does not match its CRC). A frame cut off
    by the end of the stream is simply never completed (``pending_bytes`` shows it).
    """

    def __init__(self, max_buffer: int = 64 << 20) -> None:
        self._buf = bytearray()
        self._max = max_buffer
        self._skipping = False  # inside a run of bytes that are not a frame: count it once
        self.counts = {"frames": 0, "resyncs": 0, "crc_errors": 0}

    @property
    def pending_bytes(self) -> int:
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial frame (the connection was lost)."""
        self._buf.clear()
        self._skipping = False

    def feed(self, data: bytes) -> list[DepthPacket]:
        self._buf += data
        out: list[DepthPacket] = []
        while True:
            packet, done = self._next()
            if packet is not None:
                out.append(packet)
            if done:
                break
        if len(self._buf) > self._max:  # never a valid frame: drop it all
            self._buf.clear()
            self.counts["resyncs"] += 1
        return out

    def _resync(self, start: int) -> bool:
        """Drop bytes up to the next magic at or after ``start``; False if none is in view."""
        i = self._buf.find(DEPTH_MAGIC, start)
        if not self._skipping:
            self.counts["resyncs"] += 1
        self._skipping = True
        if i < 0:  # keep a tail that may be the start of a magic
            del self._buf[: max(0, len(self._buf) - (len(DEPTH_MAGIC) - 1))]
            return False
        del self._buf[:i]
        return True

    def _next(self) -> tuple[DepthPacket | None, bool]:
        """(a frame or None, whether to wait for more bytes)."""
        buf = self._buf
        if len(buf) < DEPTH_HEADER.size:
            if buf and not DEPTH_MAGIC.startswith(bytes(buf[:4])):
                return None, not self._resync(1)
            return None, True
        magic, ver, dtype, _, seq, t, t_unix, h, w, nbytes, crc = DEPTH_HEADER.unpack_from(buf)
        item = _DTYPES[dtype].itemsize if dtype in _DTYPES else 0
        sane = (
            magic == DEPTH_MAGIC
            and ver == DEPTH_VERSION
            and item > 0
            and 0 < h <= MAX_DEPTH_SIDE
            and 0 < w <= MAX_DEPTH_SIDE
            and nbytes == h * w * item
        )
        if not sane:
            return None, not self._resync(1)
        end = DEPTH_HEADER.size + nbytes
        if len(buf) < end:
            return None, True
        payload = bytes(buf[DEPTH_HEADER.size : end])
        if zlib.crc32(payload) != crc:
            self.counts["crc_errors"] += 1
            self._skipping = True  # counted as a CRC error, not also as a resync
            return None, not self._resync(1)
        del buf[:end]
        self._skipping = False
        self.counts["frames"] += 1
        return DepthPacket(seq, t, t_unix, _payload_to_m(payload, dtype, (h, w))), False


# -- ground barometer -------------------------------------------------------------------------

BARO_MAGIC = b"NFGB"
BARO_FORMAT = struct.Struct("<4sIdddd")


@dataclass(frozen=True, slots=True)
class BaroPacket:
    seq: int
    t: float
    t_unix: float
    pressure_pa: float
    temperature_c: float


def encode_ground_baro(
    seq: int, t: float, t_unix: float, pressure_pa: float, temperature_c: float
) -> bytes:
    return BARO_FORMAT.pack(BARO_MAGIC, seq & 0xFFFFFFFF, t, t_unix, pressure_pa, temperature_c)


def decode_ground_baro(data: bytes) -> BaroPacket:
    """Decode one datagram; ValueError names what is wrong with it."""
    if len(data) != BARO_FORMAT.size:
        raise ValueError(f"baro datagram of {len(data)} bytes, expected {BARO_FORMAT.size}")
    magic, seq, t, t_unix, p, temp = BARO_FORMAT.unpack(data)
    if magic != BARO_MAGIC:
        raise ValueError(f"baro datagram with magic {magic!r}, expected {BARO_MAGIC!r}")
    if not (np.isfinite(p) and np.isfinite(temp) and p > 0.0):
        raise ValueError(f"baro datagram with pressure {p!r} Pa, temperature {temp!r} C")
    return BaroPacket(seq, t, t_unix, p, temp)
