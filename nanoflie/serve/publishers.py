"""The network ends of ``nanoflie serve``'s sensor streams (formats: see
:mod:`nanoflie.wire.side_streams`).

- :class:`VideoHttpServer`: the PAL frames over HTTP, as ``/video.pgm`` (a lossless PGM pipe,
  each frame padded to whole 4096-byte blocks so FFmpeg reads it at once) and ``/video.mjpg``
  (multipart MJPEG, ``Content-Length`` per part, JPEG quality ``jpeg_quality``). Each client
  gets the newest frame when it is ready to take one (a slow client skips frames); frames are
  encoded once, in the first client's thread that needs them, never in the simulation loop.
  A client's ``cv2.VideoCapture`` opens when the first frame after its request arrives (with
  FFmpeg's default 5 MB probe it reads a dozen frames first:
  :class:`~nanoflie.hardware.camera.VideoCaptureSource` opens URLs with a 32-byte probe).
- :class:`TcpFramePublisher`: one byte string per frame to every connected TCP client, each
  with its own sender thread and a short queue (a slow client loses its oldest frames).
- :class:`UdpPublisher`: datagrams to subscribers, who subscribe by sending any datagram and
  expire after ``subscription_timeout_s`` without renewal (as the mocap stream).

Everything is bounded: at most :data:`MAX_STREAM_CLIENTS` connections per TCP or HTTP server
(one more is answered and closed, and counted in ``refused``), at most :data:`MAX_SUBSCRIBERS`
per UDP stream, a client that takes nothing for :data:`CLIENT_TIMEOUT_S` is dropped, and
:meth:`close` returns within about :data:`CLOSE_S` whatever the clients do (their sockets are
shut down first, so a thread blocked on a client that does not read wakes up at once).
"""

from __future__ import annotations

import logging
import queue
import select
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from nanoflie.core.errors import LinkError
from nanoflie.wire.side_streams import VIDEO_PATHS, encode_pgm_frame, video_url

logger = logging.getLogger(__name__)

BOUNDARY = b"nanoflieframe"
MAX_STREAM_CLIENTS = 32  # connections (and so threads) per video or depth server
MAX_SUBSCRIBERS = 64  # per UDP stream: the sends run on the simulation's thread
CLIENT_TIMEOUT_S = 5.0  # a connected client that takes nothing this long is dropped
CLOSE_S = 1.0  # close() waits this long in all for the client threads


def _limit_notice(what: str, kind: str, limit: int, refused: int) -> None:
    """The first refusal, then every 100th, is logged."""
    if refused % 100 == 1:
        logger.warning("%s stream: %d %s already; refused one more (%d refused so far)",
                       what, limit, kind, refused)


class _BoundedHttpServer(ThreadingHTTPServer):
    """A thread per connection, at most ``max_clients`` of them: one more gets a 503."""

    daemon_threads = True
    block_on_close = False
    request_queue_size = 64  # socketserver's 5 would stall connects before they are refused

    def __init__(self, address, handler, max_clients: int) -> None:
        super().__init__(address, handler)
        self.max_clients = max_clients
        self._slots = threading.BoundedSemaphore(max_clients)
        self.refused = 0

    def process_request(self, request, client_address) -> None:
        if not self._slots.acquire(blocking=False):
            self.refused += 1
            _limit_notice("video", "connections", self.max_clients, self.refused)
            try:
                request.sendall(b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\n\r\n")
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()
            raise

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()


def _bind_error(what: str, host: str, port: int, exc: OSError) -> LinkError:
    return LinkError(
        f"cannot bind the {what} stream to {host}:{port} ({exc}); pass another "
        f"{what} port (--{what}-port) or 0 for a free one"
    )


class VideoHttpServer:
    """Serves the newest grey frame to ``cv2.VideoCapture`` clients (see the module docstring)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, jpeg_quality: int = 95,
                 max_clients: int = MAX_STREAM_CLIENTS) -> None:
        self.host, self._port_req = host, port
        self.max_clients = max_clients
        self.jpeg_quality = int(jpeg_quality)
        self._cond = threading.Condition()
        self._seq = -1
        self._image: np.ndarray | None = None
        self._encoded: dict[str, tuple[int, bytes]] = {}
        self._closed = False
        self._httpd: _BoundedHttpServer | None = None
        self._thread: threading.Thread | None = None
        self.clients = 0
        self.frames_sent = 0
        self.published = 0

    @property
    def address(self) -> tuple[str, int]:
        if self._httpd is None:
            raise LinkError("the video server is not started; call start() first")
        return self._httpd.server_address[:2]

    def url(self, kind: str = "pgm") -> str:
        return video_url(*self.address, kind)

    def start(self) -> VideoHttpServer:
        owner = self

        class Handler(BaseHTTPRequestHandler):
            timeout = CLIENT_TIMEOUT_S  # no request line, or no frame taken, for this long

            def log_message(self, fmt: str, *args: object) -> None:
                logger.debug("video http: " + fmt, *args)

            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                owner._serve_client(self)

        try:
            httpd = _BoundedHttpServer((self.host, self._port_req), Handler, self.max_clients)
        except OSError as exc:
            raise _bind_error("video", self.host, self._port_req, exc) from exc
        self._httpd = httpd
        self._thread = threading.Thread(
            target=httpd.serve_forever, args=(0.1,), name="VideoHttpServer", daemon=True
        )
        self._thread.start()
        return self

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    @property
    def refused(self) -> int:
        """Connections turned away because ``max_clients`` were connected."""
        return 0 if self._httpd is None else self._httpd.refused

    def publish(self, image: np.ndarray) -> None:
        """Make ``image`` ((H, W) uint8) the newest frame; clients get it when they are ready."""
        with self._cond:
            self._image = image
            self._seq += 1
            self.published += 1
            self._cond.notify_all()

    # -- per client --------------------------------------------------------------------------
    def _encode(self, kind: str) -> tuple[int, bytes]:
        with self._cond:
            seq, image = self._seq, self._image
            cached = self._encoded.get(kind)
        if cached is not None and cached[0] == seq:
            return cached
        assert image is not None
        if kind == "pgm":
            data = encode_pgm_frame(image)
        else:
            import cv2

            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            jpg = buf.tobytes()
            data = (
                b"--"
                + BOUNDARY
                + b"\r\nContent-Type: image/jpeg\r\nContent-Length: "
                + str(len(jpg)).encode()
                + b"\r\n\r\n"
                + jpg
                + b"\r\n"
            )
        with self._cond:
            self._encoded[kind] = (seq, data)
        return seq, data

    def _wait_newer(self, seq: int) -> bool:
        """Wait for a frame newer than ``seq``; False when the server closes."""
        with self._cond:
            while not self._closed and self._seq <= seq:
                self._cond.wait(0.5)
            return not self._closed

    def _serve_client(self, handler: BaseHTTPRequestHandler) -> None:
        kinds = {path: kind for kind, path in VIDEO_PATHS.items()}
        kind = kinds.get(handler.path.split("?")[0])
        if kind is None:
            handler.send_error(404, f"no such stream; try {', '.join(VIDEO_PATHS.values())}")
            return
        handler.send_response(200)
        ctype = (
            "multipart/x-mixed-replace; boundary=" + BOUNDARY.decode()
            if kind == "mjpeg"
            else "image/x-portable-graymap"
        )
        handler.send_header("Content-Type", ctype)
        handler.send_header("Cache-Control", "no-cache")
        handler.end_headers()
        self.clients += 1
        logger.info("video client %s:%d on %s", *handler.client_address[:2], handler.path)
        with self._cond:
            last = self._seq  # from the next frame on
        try:
            while self._wait_newer(last):
                last, data = self._encode(kind)
                handler.wfile.write(data)
                handler.wfile.flush()
                self.frames_sent += 1
        except OSError:  # the client went away
            pass
        finally:
            self.clients -= 1


class TcpFramePublisher:
    """Sends each published byte string to every connected TCP client."""

    def __init__(
        self, what: str, host: str = "127.0.0.1", port: int = 0, queue_frames: int = 2,
        max_clients: int = MAX_STREAM_CLIENTS,
    ) -> None:
        self.what, self.host, self._port_req = what, host, port
        self.queue_frames = queue_frames
        self.max_clients = max_clients
        self.refused = 0  # connections turned away: max_clients were connected
        self._sock: socket.socket | None = None
        self._clients: list[queue.Queue[bytes | None]] = []
        self._conns: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.sent = 0
        self.dropped = 0  # frames a slow client did not take in time

    @property
    def address(self) -> tuple[str, int]:
        if self._sock is None:
            raise LinkError(f"the {self.what} stream is not started; call start() first")
        return self._sock.getsockname()[:2]

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def start(self) -> TcpFramePublisher:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self._port_req))
        except OSError as exc:
            sock.close()
            raise _bind_error(self.what, self.host, self._port_req, exc) from exc
        sock.listen(64)
        sock.settimeout(0.1)
        self._sock = sock
        self._spawn(self._accept, f"{self.what}-accept")
        return self

    def _spawn(self, target, name: str, *args) -> None:
        th = threading.Thread(target=target, args=args, name=name, daemon=True)
        th.start()
        self._threads.append(th)

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                assert self._sock is not None
                conn, addr = self._sock.accept()
            except (TimeoutError, OSError):
                continue
            with self._lock:
                full = len(self._clients) >= self.max_clients
                if full:
                    self.refused += 1
            if full:
                _limit_notice(self.what, "clients", self.max_clients, self.refused)
                conn.close()
                continue
            logger.info("%s client %s:%d", self.what, *addr[:2])
            conn.settimeout(CLIENT_TIMEOUT_S)  # a client that does not read is dropped
            q: queue.Queue[bytes | None] = queue.Queue(self.queue_frames)
            with self._lock:
                self._clients.append(q)
                self._conns.add(conn)
            self._threads = [th for th in self._threads if th.is_alive()]
            self._spawn(self._send_loop, f"{self.what}-send", conn, q)

    def _send_loop(self, conn: socket.socket, q: queue.Queue[bytes | None]) -> None:
        try:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            while not self._stop.is_set():
                try:
                    data = q.get(timeout=0.2)
                except queue.Empty:
                    continue
                if data is None:
                    break
                conn.sendall(data)
                self.sent += 1
        except OSError:
            pass
        finally:
            with self._lock:
                if q in self._clients:
                    self._clients.remove(q)
                self._conns.discard(conn)
            conn.close()

    def publish(self, data: bytes) -> None:
        with self._lock:
            clients = list(self._clients)
        for q in clients:
            while True:
                try:
                    q.put_nowait(data)
                    break
                except queue.Full:
                    try:
                        q.get_nowait()
                        self.dropped += 1
                    except queue.Empty:
                        pass

    def close(self) -> None:
        """Stop; returns within about :data:`CLOSE_S` even with clients that do not read."""
        self._stop.set()
        with self._lock:
            for q in self._clients:
                try:
                    q.put_nowait(None)
                except queue.Full:
                    pass
            conns = list(self._conns)
        for conn in conns:  # wakes a sender blocked on a full socket buffer
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        deadline = time.monotonic() + CLOSE_S
        for th in self._threads:
            th.join(max(0.0, deadline - time.monotonic()))
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class UdpPublisher:
    """Datagrams to subscribers; call :meth:`serve_requests` often (non-blocking)."""

    def __init__(
        self, what: str, host: str = "127.0.0.1", port: int = 0,
        subscription_timeout_s: float = 5.0, max_subscribers: int = MAX_SUBSCRIBERS,
    ) -> None:
        self.what, self.host, self._port_req = what, host, port
        self.subscription_timeout_s = subscription_timeout_s
        self.max_subscribers = max_subscribers
        self.refused = 0  # subscriptions turned away: max_subscribers were subscribed
        self._sock: socket.socket | None = None
        self.subscribers: dict[tuple[str, int], float] = {}
        self.sent = 0

    @property
    def address(self) -> tuple[str, int]:
        if self._sock is None:
            raise LinkError(f"the {self.what} stream is not started; call start() first")
        return self._sock.getsockname()[:2]

    def start(self) -> UdpPublisher:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self._port_req))
        except OSError as exc:
            sock.close()
            raise _bind_error(self.what, self.host, self._port_req, exc) from exc
        sock.setblocking(False)
        self._sock = sock
        return self

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def serve_requests(self) -> None:
        sock = self._sock
        if sock is None:
            return
        now = time.monotonic()
        self.subscribers = {
            a: t for a, t in self.subscribers.items() if now - t < self.subscription_timeout_s
        }
        while select.select([sock], [], [], 0.0)[0]:
            try:
                _, addr = sock.recvfrom(256)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            if addr not in self.subscribers:
                if len(self.subscribers) >= self.max_subscribers:
                    self.refused += 1
                    _limit_notice(self.what, "subscribers", self.max_subscribers, self.refused)
                    continue
                logger.info("%s subscriber %s:%d", self.what, *addr[:2])
            self.subscribers[addr] = now

    def send(self, data: bytes) -> None:
        if self._sock is None:
            return
        for addr in list(self.subscribers):
            try:
                self._sock.sendto(data, addr)
                self.sent += 1
            except OSError as exc:
                logger.debug("%s send to %s failed: %r", self.what, addr, exc)
