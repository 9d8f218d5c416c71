"""A python-can bus between two processes over a connected socket pair: the CANopen master
in the controller's process, the simulated nodes in a process of their own (nodes_process).

Frames travel as datagrams of an AF_UNIX SOCK_SEQPACKET socket pair (boundaries kept, in
order, never lost while there is room: 4 MiB a direction; when there is none the sender
waits up to its send_timeout_s, then the send fails as a CAN controller's full transmit
queue), each frame 24 bytes of `FRAME` (send time [s] since the epoch, identifier, flags,
DLC, 8 data bytes). `send` puts one frame in a datagram; `send_many` puts up to
`BATCH_FRAMES` frames sent together in one (a SYNC with the RPDOs before it, a node
set's answers to a SYNC), as a USB CAN adapter carries several frames per transfer:
one system call for all, and one release of the interpreter's lock instead of one per
frame, where another thread of the process could take it for a switch interval. The
receiver takes them one at a time, in order, as if sent one by one. The pair belongs to the two
processes alone: no address, no port, no multicast group, so two sessions on one machine
never hear each other. When one end closes (its process ended or died), the other's recv
raises `PeerClosed`.

Measured on the 2-core machine (1,000 frames, a quiet machine): 2.3 us of CPU to send a
frame and 4.1 us to receive one, a round trip between two processes 81 to 88 us (p50),
131 to 152 us (p99), 0.6 ms at most; python-can's `udp_multicast` over the loopback took
19 to 23 us to send and 11 us to receive, round trips of 95 to 102 us (p50) and up to
5.7 ms, echoed every frame back to its sender (1,000 of 1,000, to be received and thrown
away), lost frames when a burst outran the receiver (256 of 1,000 arrived), and needs a
port of its own per session (its sockets bind the port with SO_REUSEPORT on every
address, so a second session on the same port hears the first, whatever its group).
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
import time
from collections import deque

import can

#: send time [s], identifier, flags (FLAG_*), DLC, data (8 bytes, zero-padded)
FRAME = struct.Struct("<dIBB8s")
FLAG_EXTENDED = 1
FLAG_REMOTE = 2
FLAG_ERROR = 4


class PeerClosed(can.CanOperationError):
    """The other end of the pipe closed: its process ended."""


#: send buffer of each end [bytes] (the kernel caps it at net.core.wmem_max): 10,923 frames
#: waiting on the 2-core machine, half a minute of the nodes' heartbeats while the master
#: does not read (a first tick that compiles, a run's report); the default 208 KiB held 278
BUFFER_BYTES = 1 << 22

#: frames in one datagram at most (send_many)
BATCH_FRAMES = 64
DATAGRAM_BYTES = BATCH_FRAMES * FRAME.size


def socket_pair() -> tuple[socket.socket, socket.socket]:
    """Two connected ends for two PipeBus handles (one for each process)."""
    ends = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for end in ends:
        with contextlib.suppress(OSError):
            end.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, BUFFER_BYTES)
    return ends


def encode(msg: can.Message, timestamp: float) -> bytes:
    """One frame as its datagram."""
    flags = (
        (FLAG_EXTENDED if msg.is_extended_id else 0)
        | (FLAG_REMOTE if msg.is_remote_frame else 0)
        | (FLAG_ERROR if msg.is_error_frame else 0)
    )
    return FRAME.pack(timestamp, msg.arbitration_id, flags, msg.dlc, bytes(msg.data))


def decode(raw: bytes, channel: str) -> can.Message:
    """A datagram as the frame it carries (received: is_rx)."""
    timestamp, identifier, flags, dlc, data = FRAME.unpack(raw)
    return can.Message(
        timestamp=timestamp,
        arbitration_id=identifier,
        is_extended_id=bool(flags & FLAG_EXTENDED),
        is_remote_frame=bool(flags & FLAG_REMOTE),
        is_error_frame=bool(flags & FLAG_ERROR),
        dlc=dlc,
        data=b"" if flags & FLAG_REMOTE else data[: min(dlc, 8)],
        channel=channel,
        is_rx=True,
        check=False,
    )


class PipeBus(can.BusABC):
    """One end of a socket pair as a python-can bus (module docstring). `sock`: the end
    (the bus owns it from now on: shutdown closes it). send_timeout_s [s]: how long a send
    waits for room in the peer's buffer when no timeout is given (then CanOperationError:
    a stalled peer must not stall the sender's loop). tap: a deque that every frame sent
    (as sent, taken by the peer or not) and received is appended to (the nodes' process
    records the bus from it)."""

    def __init__(
        self,
        sock: socket.socket,
        *,
        channel: str = "pipe",
        send_timeout_s: float = 0.05,
        tap: deque[can.Message] | None = None,
        **kwargs: object,
    ) -> None:
        self._sock = sock
        self.eof = False  # the peer's end closed and every frame it sent was received
        self.send_timeout_s = send_timeout_s
        self.tap = tap
        self._sock.setblocking(False)
        self.channel_info = f"socket pair {channel}"
        self._channel = channel
        self._closed = False
        self._received: deque[can.Message] = deque()  # the rest of the last datagram's frames
        super().__init__(channel=channel, **kwargs)  # type: ignore[arg-type]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send `msg` (blocks while the peer's buffer is full, up to `timeout` [s])."""
        self._send_datagram(encode(msg, time.time()), timeout)

    def send_many(self, messages: list[can.Message], timeout: float | None = None) -> None:
        """Send `messages` in this order, in one datagram (up to BATCH_FRAMES; more go in
        as many datagrams as they need); blocks and fails as `send`."""
        now = time.time()
        for start in range(0, len(messages), BATCH_FRAMES):
            chunk = messages[start : start + BATCH_FRAMES]
            self._send_datagram(b"".join([encode(msg, now) for msg in chunk]), timeout)

    def _send_datagram(self, data: bytes, timeout: float | None) -> None:
        if self.tap is not None:  # on the bus as its sender sees it, whether the peer takes it or not
            for at in range(0, len(data), FRAME.size):
                sent = decode(data[at : at + FRAME.size], self._channel)
                sent.is_rx = False
                self.tap.append(sent)
        try:
            try:
                self._sock.send(data)
            except BlockingIOError:
                wait = self.send_timeout_s if timeout is None else timeout
                _, writable, _ = select.select([], [self._sock], [], wait)
                if not writable:
                    raise can.CanOperationError("the pipe bus is full (the peer does not read)") from None
                self._sock.send(data)
        except (BrokenPipeError, ConnectionResetError) as err:
            raise PeerClosed(f"pipe bus {self._channel}: the peer closed") from err
        except OSError as err:
            raise can.CanOperationError(f"pipe bus {self._channel}: send failed: {err}") from err

    def _read(self) -> bytes | None:
        """One datagram; None when none waits, b"" at the end of the peer's frames. A peer
        that closed with frames of ours unread makes Linux report ECONNRESET once, before
        the frames still queued here: those are read after it, then the end."""
        try:
            return self._sock.recv(DATAGRAM_BYTES)
        except BlockingIOError:
            return None
        except ConnectionResetError:
            try:
                return self._sock.recv(DATAGRAM_BYTES)
            except (BlockingIOError, ConnectionResetError):
                return b""
        except OSError as err:
            raise can.CanOperationError(f"pipe bus {self._channel}: receive failed: {err}") from err

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._received:
            return self._received.popleft(), False
        raw = self._read()
        if raw is None:
            if timeout is not None and timeout <= 0.0:
                return None, False
            readable, _, _ = select.select([self._sock], [], [], timeout)
            if not readable:
                return None, False
            raw = self._read()
            if raw is None:
                return None, False
        if not raw:
            self.eof = True
            raise PeerClosed(f"pipe bus {self._channel}: the peer closed")
        size = FRAME.size
        if len(raw) % size:
            raise can.CanOperationError(
                f"pipe bus {self._channel}: a datagram of {len(raw)} bytes; expected a multiple of {size}"
            )
        message = decode(raw[:size], self._channel)
        if self.tap is not None:
            self.tap.append(message)
        for at in range(size, len(raw), size):
            later = decode(raw[at : at + size], self._channel)
            self._received.append(later)
            if self.tap is not None:
                self.tap.append(later)
        return message, False

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        """Close this end (idempotent); the peer's recv then raises PeerClosed."""
        if self._closed:
            return
        self._closed = True
        super().shutdown()
        self._sock.close()
