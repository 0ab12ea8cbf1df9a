"""Console output (CRTP port 0), chunked as ``console.c`` chunks it.

The firmware collects printed characters in one packet and sends it at a newline or when it
holds 30 bytes; a line without its newline waits for more text. Packets wait in the radio's
transmit queue (200 packets) until a client links, which is why a client that connects
after boot still sees the banner; here they wait in :class:`ConsoleStream`'s queue, bounded
the same way (the oldest go first). Text is sent as ASCII (other characters become ``?``):
cflib decodes each packet as UTF-8 alone, and a multi-byte character split over two
packets would raise in its callback.
"""

from __future__ import annotations

from collections import deque

CONSOLE_MAX = 30
TX_QUEUE = 200  # crtp.c, CRTP_TX_QUEUE_SIZE


class ConsoleStream:
    def __init__(self, queue_packets: int = TX_QUEUE):
        self._line = bytearray()
        self._queue: deque[bytes] = deque(maxlen=queue_packets)
        self.packets = 0
        self.dropped = 0

    def write(self, text: str) -> None:
        """Add printed text; whole packets join the queue."""
        for byte in text.encode("ascii", "replace"):
            self._line.append(byte)
            if byte == 0x0A or len(self._line) >= CONSOLE_MAX:
                self._push(bytes(self._line))
                self._line.clear()

    def flush(self) -> None:
        """``consoleFlush``: send a partial line now."""
        if self._line:
            self._push(bytes(self._line))
            self._line.clear()

    def _push(self, packet: bytes) -> None:
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append(packet)
        self.packets += 1

    def take(self, limit: int | None = None) -> list[bytes]:
        """Up to ``limit`` queued packets (all by default), oldest first, off the queue."""
        n = len(self._queue) if limit is None else min(limit, len(self._queue))
        return [self._queue.popleft() for _ in range(n)]

    def pending(self) -> int:
        return len(self._queue)
