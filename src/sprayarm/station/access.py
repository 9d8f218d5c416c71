"""Who may do what at the station: roles, the access key and the one operator who holds
motion. Decided on the server for every request, whatever the page shows.

- Roles: viewer (watches; may press the e-stop: stopping is never refused), operator
  (motion, pump, measuring, reset) and engineer (the operator's rights and the host
  parameters). A page starts as viewer and asks for a role.
- The station binds 127.0.0.1 unless told otherwise; any other address needs an access
  key (`--token`), refused at start without one. With a key, the roles operator and
  engineer need it (compared in constant time); viewer does not.
- Motion (mode buttons, enable, pump on, measuring, reset, jog) is held by one client at
  a time: the first operator or engineer who asks takes it; a second one is refused and
  told who holds it, until the holder releases it, takes the viewer role or disconnects.
  Stopping requests (release enable, pump off, stop measuring, e-stop) need no hold.
"""

from __future__ import annotations

import hmac
import ipaddress
from dataclasses import dataclass
from typing import Literal, NamedTuple

from sprayarm.errors import InputError

Role = Literal["viewer", "operator", "engineer"]
ROLES: tuple[Role, ...] = ("viewer", "operator", "engineer")
#: the least role of each request, which needs no motion hold (the stopping requests, the
#: parameters, the export); a request not named here needs "operator" and the hold
LEAST_ROLE: dict[str, Role] = {
    "emergency_stop": "viewer",
    "release_enable": "operator",
    "pump_off": "operator",
    "stop_measuring": "operator",
    "parameter": "engineer",
    "export": "viewer",
    "training": "operator",
}


class Verdict(NamedTuple):
    """The decision on one request: allowed, and why not (or what was taken)."""

    allowed: bool
    reason: str


@dataclass
class _Client:
    role: Role = "viewer"
    name: str = ""


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and "localhost"."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Access:
    """The station's access rules (module docstring). host: the address the station binds;
    token: the access key (required for a host that is not loopback)."""

    def __init__(self, *, host: str, token: str | None) -> None:
        if token is not None and (not isinstance(token, str) or len(token) < 8):
            raise InputError("token: an access key needs at least 8 characters")
        if not is_loopback(host) and token is None:
            raise InputError(
                f"host {host!r} is reachable from other machines: give an access key with --token"
                " (or bind 127.0.0.1)"
            )
        self.host, self._token = host, token
        self._clients: dict[int, _Client] = {}
        self.holder: int | None = None  # the client that holds motion

    @property
    def needs_key(self) -> bool:
        """Operator and engineer need the access key."""
        return self._token is not None

    def connect(self, client_id: int) -> None:
        """A new page: viewer until it asks for a role."""
        self._clients[client_id] = _Client(name=f"viewer {client_id}")

    def disconnect(self, client_id: int) -> bool:
        """A page gone; True when it held motion (released now)."""
        self._clients.pop(client_id, None)
        return self.release(client_id)

    def role(self, client_id: int) -> Role:
        """The client's role (viewer for an unknown client)."""
        client = self._clients.get(client_id)
        return client.role if client is not None else "viewer"

    def who(self, client_id: int) -> str:
        """The client as the protocol names it: "operator 3"."""
        client = self._clients.get(client_id)
        return client.name if client is not None else f"unknown client {client_id}"

    def login(self, client_id: int, role: str, key: str = "") -> Verdict:
        """Take a role; the access key is checked when the station has one."""
        if role not in ROLES:
            return Verdict(False, f"role {role!r} is not valid; expected one of {', '.join(ROLES)}")
        client = self._clients.setdefault(client_id, _Client())
        token = self._token
        if (
            role != "viewer"
            and token is not None
            and not hmac.compare_digest(str(key).encode(), token.encode())
        ):
            return Verdict(False, f"role {role}: wrong access key")
        client.role = role  # type: ignore[assignment]
        client.name = f"{role} {client_id}"
        if role == "viewer":
            self.release(client_id)
        return Verdict(True, f"role {role}")

    def release(self, client_id: int) -> bool:
        """Give motion back; True when the client held it."""
        if self.holder == client_id:
            self.holder = None
            return True
        return False

    def holder_text(self) -> str:
        """Who holds motion, for the pages: "operator 3" or "nobody"."""
        return "nobody" if self.holder is None else self.who(self.holder)

    def check(self, client_id: int, request: str) -> Verdict:
        """May this client make this request (a control unit action, "jog", "parameter",
        "export", "training")? Takes the motion hold for a motion request when free."""
        role = self.role(client_id)
        least = LEAST_ROLE.get(request, "operator")
        if ROLES.index(role) < ROLES.index(least):
            return Verdict(False, f"{request}: role {role} may not; needs {least}")
        if request in LEAST_ROLE:
            return Verdict(True, role)
        if self.holder is None:
            self.holder = client_id
            return Verdict(True, f"{self.who(client_id)} holds motion")
        if self.holder != client_id:
            return Verdict(False, f"{request}: motion is held by {self.holder_text()}")
        return Verdict(True, role)
