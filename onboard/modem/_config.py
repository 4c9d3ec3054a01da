"""The modem session's settings, validated once, with the key named in every error."""

from __future__ import annotations

import math

from collections.abc import Mapping
from dataclasses import dataclass, fields

from .errors import SessionConfigError

_SECONDS = ("command_timeout_s", "retry_backoff_s", "handshake_retry_s", "keepalive_s", "cycle_timeout_s", "ack_timeout_s",
            "rx_timeout_s", "reboot_timeout_s")


@dataclass(frozen=True)
class TxWindow:
    """A TDMA slot of our own: data cycles start only in the first `open_s` seconds of it, by the modem's UTC clock.

    The slot recurs at epoch_s + slot * slot_s + k * cycle_s (POSIX s). A beacon network whose cycle is full of
    beacon slots has no room for anyone else: a packet sent at a random time overlaps a beacon arrival and both are
    lost at the receivers, so the vehicle's Acks and status and the operator's commands each get their own slot.

    `data_by_s`: the modem's request for the data ($CADRQ) is answered with data only until this many seconds into
    the slot (default `open_s` + 1 s: an FSK cycle init takes 0.4 s before the request); a request answered later
    (the host was starved, the port stalled) would put the data packet past the slot's end, so it gets no data and
    the send waits for the next slot. `data_by_s` plus the data packet's airtime must fit in `slot_s` (rate 0, one
    32-byte frame: 3.5 s)."""

    cycle_s: float
    slot_s: float
    slot: int
    epoch_s: float = 0.0
    open_s: float = 1.0
    data_by_s: float | None = None

    def __post_init__(self):
        if not (self.cycle_s > 0 and 0 < self.slot_s <= self.cycle_s and 0 < self.open_s <= self.slot_s):
            raise SessionConfigError("tx_window", f"needs cycle_s > 0, 0 < slot_s <= cycle_s, 0 < open_s <= slot_s; got {self}")
        if not (isinstance(self.slot, int) and 0 <= self.slot * self.slot_s < self.cycle_s):
            raise SessionConfigError("tx_window.slot", f"slot {self.slot!r} does not fit a {self.cycle_s:g} s cycle of {self.slot_s:g} s slots")
        if self.data_by_s is None:
            object.__setattr__(self, "data_by_s", min(self.slot_s, self.open_s + 1.0))
        if not self.open_s <= self.data_by_s <= self.slot_s:
            raise SessionConfigError("tx_window.data_by_s", f"must lie in [open_s, slot_s], got {self.data_by_s!r}")

    def opening(self, utc_s: float) -> float:
        """The start of the latest occurrence of the slot at or before utc_s."""
        start = self.epoch_s + self.slot * self.slot_s
        return start + math.floor((utc_s - start) / self.cycle_s) * self.cycle_s

    def next_open(self, utc_s: float, margin_s: float = 0.0) -> float:
        """The earliest time >= utc_s at which a cycle may start (utc_s itself when the window is open). With a clock
        uncertain by `margin_s` the window shrinks by that much at both ends, so that the true time lies inside it
        (the caller holds when 2 * margin_s >= open_s: nothing is left of the window)."""
        opening = self.opening(utc_s - margin_s)  # so utc_s >= opening + margin_s
        if utc_s < opening + self.open_s - margin_s:
            return utc_s
        return opening + self.cycle_s + margin_s

    def data_deadline(self, opening_utc_s: float) -> float:
        """The last modem time at which the slot opening at `opening_utc_s` may still be given its data."""
        return opening_utc_s + self.data_by_s


@dataclass(frozen=True)
class SessionConfig:
    """What the session needs to know. `nvram` is written in order during the handshake ($CCCFG,name,value);
    SRC is checked against `modem_id`, and written only if `nvram` names it. `modem_id = None`: the handshake's SRC
    step learns the id from the modem (a console's modem, whatever it is set to); it cannot be rebooted first."""

    modem_id: int | None
    nvram: tuple[tuple[str, str], ...] = (("RXP", "1"), ("REV", "1"))
    clock_mode_encoding: str = "bitfield"  # $CACST/$CAXST clock mode: "bitfield" (MM2 >= 2.0.26038) or "enum" (0-3)
    command_timeout_s: float = 2.0
    retries: int = 3
    retry_backoff_s: float = 0.5  # after a $CAERR answering our command
    handshake_retry_s: float = 5.0
    keepalive_s: float = 10.0  # $CCTMQ,0 when idle this long (0: never)
    cycle_timeout_s: float = 20.0  # $CCCYC written -> $CAXST
    ack_timeout_s: float = 15.0  # $CAXST -> every $CAACK
    rx_timeout_s: float = 15.0  # start of a received packet -> its $CACST
    max_queued_sends: int = 32
    max_consecutive_failures: int = 3
    reboot_on_start: bool = False  # $CCMSC,id,id,0 first; skipped if the modem refuses it or stays silent
    reboot_timeout_s: float = 10.0
    tx_window: TxWindow | None = None  # None: a data cycle starts as soon as the modem is free

    def __post_init__(self):
        if self.modem_id is not None and (isinstance(self.modem_id, bool) or not isinstance(self.modem_id, int)
                                          or not 1 <= self.modem_id <= 127):
            raise SessionConfigError("modem_id", f"must be an integer 1..127 (0 is broadcast), got {self.modem_id!r}")
        if self.modem_id is None and self.reboot_on_start:
            raise SessionConfigError("reboot_on_start", "needs modem_id: $CCMSC names the modem it reboots")
        if self.clock_mode_encoding not in ("bitfield", "enum"):
            raise SessionConfigError("clock_mode_encoding", f"must be 'bitfield' or 'enum', got {self.clock_mode_encoding!r}")
        for name, value in self.nvram:
            for text in (name, value):
                if not isinstance(text, str) or not text or any(ch in text for ch in ",*$\r\n") or not text.isascii():
                    raise SessionConfigError(f"nvram.{name}", f"{text!r} cannot be written in a sentence")
        for key in _SECONDS:
            if key != "keepalive_s" and not getattr(self, key) > 0:
                raise SessionConfigError(key, f"must be positive, got {getattr(self, key)!r}")
        if self.keepalive_s < 0:
            raise SessionConfigError("keepalive_s", f"must be >= 0, got {self.keepalive_s!r}")
        for key in ("retries", "max_queued_sends", "max_consecutive_failures"):
            value = getattr(self, key)
            if not isinstance(value, int) or value < (0 if key == "retries" else 1):
                raise SessionConfigError(key, f"must be a {'non-negative' if key == 'retries' else 'positive'} integer, got {value!r}")

    @classmethod
    def from_dict(cls, raw: Mapping) -> "SessionConfig":
        """From a config table (e.g. the `[modem]` table of the vehicle TOML); `nvram` may be a table of name = value."""
        known = {f.name for f in fields(cls)}
        unknown = set(raw) - known
        if unknown:
            raise SessionConfigError(sorted(unknown)[0], f"unknown setting (known: {sorted(known)})")
        values = dict(raw)
        if "modem_id" not in values:
            raise SessionConfigError("modem_id", "missing")
        if "nvram" in values:
            nvram = values["nvram"]
            items = nvram.items() if isinstance(nvram, Mapping) else nvram
            try:
                values["nvram"] = tuple((str(name), str(int(v) if isinstance(v, bool) else v)) for name, v in items)
            except (TypeError, ValueError):
                raise SessionConfigError("nvram", f"must be a table of name = value, got {nvram!r}") from None
        for key in _SECONDS:
            if key in values and isinstance(values[key], int) and not isinstance(values[key], bool):
                values[key] = float(values[key])
        return cls(**values)


__all__ = ["SessionConfig", "TxWindow"]
