"""Opening a python-can bus by interface name and channel, with a lighter `virtual` bus.

python-can's virtual bus deep-copies every frame for every other handle on the channel
(about 15 us a copy on the 2-core machine); at 500 Hz with 16 nodes that is most of the
bus's CPU time. `open_bus` returns, for the `virtual` interface, a VirtualBus whose send
builds the copies with the Message constructor instead (the same fields, a few us). It
shares python-can's channels, so it talks to plain virtual buses of the same channel;
should a future python-can lay out its virtual bus differently, the plain send is used.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from pathlib import Path
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from sprayarm.errors import InputError


class LightVirtualBus(VirtualBus):
    """python-can's VirtualBus with a send that copies frames without deepcopy.
    `fail_sends` (fault injection): every send raises CanOperationError, as a bus-off."""

    fail_sends = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_sends:
            raise can.CanOperationError("bus off (injected)")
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


def standard_frame(cob_id: int, data: bytes) -> can.Message:
    """A frame with an 11-bit identifier, unchecked (the master's and the nodes' own PDOs
    and SYNC, whose fields their callers build)."""
    return can.Message(arbitration_id=cob_id, data=data, is_extended_id=False, check=False)


def frame_bits(data_bytes: int) -> int:
    """The longest time a classic CAN frame with an 11-bit identifier and `data_bytes` of
    data (0-8) takes on the bus [bit times]: 47 bits of frame (the interframe space
    included) and 8 per byte, and the worst case of stuff bits in the 34 + 8n bits that are
    stuffed (Davis, Burns, Bril, Lukkien: "Controller Area Network (CAN) schedulability
    analysis", Real-Time Systems 35, 2007, eq. 4). 55 for a SYNC, 135 for 8 bytes."""
    if isinstance(data_bytes, bool) or not isinstance(data_bytes, int) or not 0 <= data_bytes <= 8:
        raise InputError(f"data_bytes: {data_bytes!r}; a classic CAN frame has 0 to 8")
    stuffed = 34 + 8 * data_bytes
    return 13 + stuffed + (stuffed - 1) // 4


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


def realtime(priority: int | None) -> str:
    """Run the calling thread SCHED_FIFO at `priority` (1-99) when the system allows it;
    returns the policy it got ("SCHED_FIFO 49", "default", or "default (why not)")."""
    if priority is None:
        return "default"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as err:
        return f"default ({err})"
    return f"SCHED_FIFO {priority}"


class BusRecorder:
    """Records every frame on `channel` into `path` with can.Logger (the format by the
    file's extension), from a handle of its own read by a thread of its own (SCHED_FIFO at
    `priority` when given: a logger thread preempted while it holds the interpreter would
    hold up the loop). `stop()` writes the rest and closes the file (idempotent)."""

    def __init__(self, path: Path, interface: str, channel: str, *, priority: int | None = None) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._logger = can.Logger(str(path))
        except (OSError, ValueError) as err:
            raise InputError(f"can_log: {str(path)!r}: cannot write it: {err}") from err
        try:
            self._bus = open_bus(interface, channel)
        except InputError:
            self._logger.stop()
            raise
        self.path = path
        self.frames = 0
        self._priority = priority
        self._stop = threading.Event()
        self._thread: threading.Thread | None = threading.Thread(
            target=self._record, name="canopen-log", daemon=True
        )
        self._thread.start()

    def _record(self) -> None:
        realtime(self._priority)
        bus, logger = self._bus, self._logger
        while True:
            try:
                message = bus.recv(timeout=0.05)
            except can.CanError:
                continue
            if message is None:
                if self._stop.is_set():
                    return
                continue
            logger(message)
            self.frames += 1

    def stop(self) -> None:
        """Take the frames still queued, then close the file and the handle."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._thread = None
        self._logger.stop()
        self._bus.shutdown()
