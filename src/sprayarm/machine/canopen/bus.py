"""Opening a python-can bus by interface name and channel, with a lighter `virtual` bus.

python-can's virtual bus deep-copies every frame for every other handle on the channel
(about 15 us a copy on the 2-core machine); at 500 Hz with 16 nodes that is most of the
bus's CPU time. `open_bus` returns, for the `virtual` interface, a VirtualBus whose send
builds the copies with the Message constructor instead (the same fields, a few us). It
shares python-can's channels, so it talks to plain virtual buses of the same channel;
should a future python-can lay out its virtual bus differently, the plain send is used.
"""

from __future__ import annotations

import queue
import time
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from sprayarm.errors import InputError


class LightVirtualBus(VirtualBus):
    """python-can's VirtualBus with a send that copies frames without deepcopy."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        channel = getattr(self, "channel", None)
        own = getattr(self, "queue", None)
        if not isinstance(channel, list) or own is None or not hasattr(self, "channel_id"):
            super().send(msg, timeout)
            return
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        for target in channel:
            if target is own and not self.receive_own_messages:
                continue
            copy = can.Message(
                timestamp=timestamp,
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                channel=self.channel_id,
                dlc=msg.dlc,
                data=msg.data,
                is_fd=msg.is_fd,
                is_rx=target is not own,
                bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator,
                check=False,
            )
            try:
                target.put(copy, block=True, timeout=timeout)
            except queue.Full:
                raise can.CanOperationError("Could not send message to one or more recipients") from None


def open_bus(interface: str, channel: str, **options: Any) -> can.BusABC:
    """A bus on `channel` of python-can `interface`; InputError naming both when it cannot
    be opened (an unknown interface, a missing driver, a channel that is not there)."""
    if not isinstance(interface, str) or interface not in can.interfaces.VALID_INTERFACES:
        valid = ", ".join(sorted(can.interfaces.VALID_INTERFACES))
        raise InputError(f"can_interface: {interface!r} is not a python-can interface; valid: {valid}")
    try:
        if interface == "virtual":
            return LightVirtualBus(channel=channel, **options)
        return can.Bus(interface=interface, channel=channel, **options)
    except (can.CanError, ValueError, OSError, ImportError) as err:
        raise InputError(f"CAN interface {interface!r} channel {channel!r}: cannot open it: {err}") from err
