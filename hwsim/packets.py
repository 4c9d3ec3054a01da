"""What an emulated Micro-Modem puts on the air: a `Packet`, and the constants its halves share."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

__all__ = ["Packet", "BROADCAST", "MINI_KINDS", "UTC"]

UTC = dt.timezone.utc
BROADCAST = 0
MINI_KINDS = ("cycle_init", "ack", "ping", "ping_reply", "mini", "mini_reply")  # FSK mini-packets (13 bits)


@dataclass
class Packet:
    """One acoustic transmission. Times are true (simulation) time. For a cycle init, `src`/`dest` are the cycle's
    ADR1/ADR2 (a poll's `src` is the remote modem, not the sender)."""

    kind: str  # data, cycle_init, ack, ping, ping_reply, mini, mini_reply, pdt, pdt_reply
    src: int
    dest: int
    rate: int = 0
    frames: tuple = ()
    ack: bool = False
    value: int = 0
    frames_requested: int = 0
    num_bytes: int = 0
    duration_s: float = 0.4
    tx_time: float = 0.0
    origin: str = ""  # the sending node's name
    sender_id: int = -1  # the sending modem's id

    @property
    def psk(self) -> bool:
        return self.kind == "data" and self.rate > 0


def _iso(modem_s: float) -> dt.datetime:
    return dt.datetime.fromtimestamp(modem_s, UTC)
