"""The page's own jog channel: a WebSocket beside viser's, which carries the held jog
buttons straight to the station instead of through viser's GUI sender.

viser's client sends a GUI message through a sender that keeps only the newest message
of a 50 ms window (a key let go right after a hold message waits for the window, and is
lost when another button's hold message follows within it) and through its WebSocket
worker; the server runs the hold callback on a thread pool. This channel is one socket
per page whose messages a thread of its own hands to `Station.jog_hold` as they come.

    page                                        station (this module)
    {"hello": nonce}                    --->    the nonce names the viser client (given
                                                to that page alone, Page._on_connect)
    {"held": [labels], "n": seq}        --->    Station.jog_hold(client, labels): the
                                                same access rules, refusals logged
    {"ok": n} | {"refused": n, "reason"} <---

The page sends the set of buttons held whenever it changes and every 1/HOLD_HZ while
one is held (station.jog). The watchdog semantics are those of the buttons: a page
whose messages stop for RELEASE_S loses its jog (the engine judges the time of the
newest message), and a closed socket or a closed page releases its buttons at once.
A page whose channel does not open (another port unreachable) uses the buttons.
"""

from __future__ import annotations

import json
import secrets
import threading
from collections.abc import Callable
from typing import Any, Protocol

from sprayarm.station.adapter import Reply

#: The longest message a page sends [bytes].
MAX_MESSAGE_BYTES = 4096


class JogTarget(Protocol):
    """What the channel drives (station.server.Station)."""

    def jog_hold(self, client_id: int, labels: frozenset[str]) -> Reply: ...

    def jog_channel_closed(self, client_id: int) -> None: ...


class JogChannel:
    """The WebSocket server of the page's jog channel (module docstring) on host:port
    (port 0: a free one, `port` once started). `admit(client_id)` gives a page's nonce;
    `forget(client_id)` ends its channel; `stop()` closes all (idempotent).
    on_refused(client_id, reply) is told of every refused change of a page's buttons,
    on_changed(client_id, labels) of every accepted one (the page's publisher draws the
    first tick with it at once), after the target took it."""

    def __init__(
        self,
        target: JogTarget,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        on_refused: Callable[[int, Reply], None] | None = None,
        on_changed: Callable[[int, frozenset[str]], None] | None = None,
    ) -> None:
        self._target, self._host, self._wanted_port = target, host, port
        self._on_refused, self._on_changed = on_refused, on_changed
        self._lock = threading.Lock()
        self._clients: dict[str, int] = {}  # nonce -> viser client id
        self._sockets: dict[int, Any] = {}  # client id -> its open connection
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self.port = 0
        self.messages = 0  # messages taken (for tests and figures)

    def start(self) -> None:
        """Bind and serve in a thread of its own."""
        from websockets.sync.server import serve

        if self._server is not None:
            return
        self._server = serve(
            self._serve, self._host, self._wanted_port, compression=None, max_size=MAX_MESSAGE_BYTES
        )
        self.port = int(self._server.socket.getsockname()[1])
        self._thread = threading.Thread(
            target=self._server.serve_forever, name="sprayarm-jog-channel", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Close the server and every channel (idempotent)."""
        server, self._server = self._server, None
        if server is not None:
            server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def admit(self, client_id: int) -> str:
        """A new nonce for this page's channel (a previous one of the page is void)."""
        nonce = secrets.token_urlsafe(18)
        with self._lock:
            for old in [n for n, c in self._clients.items() if c == client_id]:
                del self._clients[old]
            self._clients[nonce] = client_id
        return nonce

    def forget(self, client_id: int) -> None:
        """The page is gone: its nonce is void and its channel closed."""
        with self._lock:
            for old in [n for n, c in self._clients.items() if c == client_id]:
                del self._clients[old]
            connection = self._sockets.pop(client_id, None)
        if connection is not None:
            connection.close(1000, "page closed")

    def _serve(self, connection: Any) -> None:
        """One page's channel, in its own thread until it closes."""
        client_id = self._hello(connection)
        if client_id is None:
            return
        refused: frozenset[str] | None = None  # the set last refused, told once
        accepted: frozenset[str] = frozenset()  # the set last accepted
        try:
            for raw in connection:
                held = _held_labels(raw)
                if held is None:
                    connection.close(1003, "expected {'held': [labels], 'n': number}")
                    return
                labels, sequence = held
                self.messages += 1
                reply = self._target.jog_hold(client_id, labels)
                if reply.accepted:
                    refused = None
                    if labels != accepted and self._on_changed is not None:
                        self._on_changed(client_id, labels)
                    accepted = labels
                    connection.send(json.dumps({"ok": sequence}))
                    continue
                connection.send(json.dumps({"refused": sequence, "reason": reply.reason}))
                if self._on_refused is not None and labels != refused:
                    self._on_refused(client_id, reply)
                refused = labels
        except Exception:  # a connection lost mid-message ends like a closed one
            pass
        finally:
            with self._lock:
                if self._sockets.get(client_id) is connection:
                    del self._sockets[client_id]
            self._target.jog_channel_closed(client_id)

    def _hello(self, connection: Any) -> int | None:
        try:
            first = json.loads(connection.recv(timeout=5.0))
            nonce = first.get("hello") if isinstance(first, dict) else None
        except Exception:
            connection.close(1008, "expected {'hello': nonce}")
            return None
        with self._lock:
            client_id = self._clients.get(nonce) if isinstance(nonce, str) else None
            if client_id is not None:
                previous = self._sockets.get(client_id)
                self._sockets[client_id] = connection
            else:
                previous = None
        if client_id is None:
            connection.close(1008, "unknown page")
            return None
        if previous is not None:
            previous.close(1000, "replaced by a newer channel of the page")
        connection.send(json.dumps({"client": client_id}))
        return client_id


def _held_labels(raw: str | bytes) -> tuple[frozenset[str], float] | None:
    """The labels and sequence number of one message, None when malformed."""
    try:
        message = json.loads(raw)
    except (ValueError, TypeError):
        return None
    if not isinstance(message, dict):
        return None
    labels, sequence = message.get("held"), message.get("n", 0)
    if not isinstance(labels, list) or not all(isinstance(label, str) for label in labels):
        return None
    if not isinstance(sequence, int | float) or isinstance(sequence, bool):
        return None
    return frozenset(labels), float(sequence)
