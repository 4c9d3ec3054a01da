"""Received packets: the receive machine of `_transitions.py`, turning the lines of one packet into one `Reception`.

A packet is reported by $CARXP (if RXP=1), then $CACYC, $CARXD per good frame or $CAMSG,BAD_CRC, $CAACK, $CAMPA...,
and closed by its $CACST (UG p.17, p.60). A packet whose $CACST never comes is reported incomplete when the next one
starts, after `rx_timeout_s`, or on a disconnect, its `unsynced_reason` "no_cacst" (not an unsynced clock: the
clock status was never heard). Each frame is decoded with the project codec, the time fields
restored against the time of arrival; an undecodable frame is its own event and counter, never an exception.
"""

from __future__ import annotations

import datetime as dt
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from codec.bits import Codec, Decoded
from codec.errors import CodecError, FieldError
from codec.nmea import ClockStatus, decode_clock_mode

from ._events import Event, Reception, RxFrame, UndecodableFrame
from ._transitions import RX_TRANSITIONS, Rx, RxInput, step

MAX_FRAMES_PER_PACKET = 16  # more than any rate carries; bounds a packet under a garbage storm


def clock_status(raw: int, encoding: str, counters: Counter) -> ClockStatus | None:
    """A $CACST/$CAXST clock mode, or None (counted) if it is not valid in `encoding`."""
    try:
        return decode_clock_mode(raw, encoding)
    except FieldError:
        counters["bad_clock_modes"] += 1
        return None


def _unsynced_reason(cst, clock: ClockStatus | None, toa_utc_s: float | None) -> str | None:
    """Why a packet's TOA cannot be used for one-way ranging (see `Reception.unsynced_reason`), or None. A missing
    $CACST comes first: without it nothing is known about the clock, and calling that "not PPS-synchronised" would
    send whoever reads the log after the modem's PPS instead of the serial line."""
    if cst is None:
        return "no_cacst"
    if clock is None:
        return "bad_clock_mode"
    if not clock.pps_synced:
        return "clock_not_pps"
    if toa_utc_s is None:
        return "no_toa"
    return None


@dataclass
class _Packet:
    detected_s: float
    deadline: float
    kind: str = "other"
    cycle: object | None = None
    frames: dict = field(default_factory=dict)
    bad_frames: int = 0


class PacketAssembler:
    def __init__(self, codec: Codec, clock_mode_encoding: str, rx_timeout_s: float, counters: Counter,
                 emit: Callable[[Event], None], utc_now: Callable[[], float | None]):
        self.codec, self.encoding, self.rx_timeout_s = codec, clock_mode_encoding, rx_timeout_s
        self.counters, self.emit, self.utc_now = counters, emit, utc_now
        self.state = Rx.IDLE
        self._packet: _Packet | None = None
        # The FSK cycle-init packet of the cycle being received: (src, dest, TOA, session time). Rate 0 sends it on
        # the PPS edge before the data packet, so its TOA, not the data's, is the one a travel time starts from.
        self._cycle_init: tuple | None = None

    @property
    def deadline(self) -> float | None:
        return self._packet.deadline if self._packet is not None else None

    def _to(self, event: RxInput) -> None:
        self.state = step(RX_TRANSITIONS, self.state, event, "receive")

    def detect(self, now_s: float) -> None:
        """$CARXP: a packet starts (the previous one, if its $CACST never came, is reported incomplete)."""
        if self._packet is not None:
            self._report()
        self._to(RxInput.DETECT)
        self._packet = _Packet(now_s, now_s + self.rx_timeout_s)

    def content(self, now_s: float, kind: str | None = None) -> _Packet:
        """A line of the current packet (opening one if RXP=0 left no $CARXP)."""
        self._to(RxInput.CONTENT)
        if self._packet is None:
            self._packet = _Packet(now_s, now_s + self.rx_timeout_s)
        if kind is not None:
            self._packet.kind = kind
        return self._packet

    def cycle(self, cyc, kind: str, now_s: float) -> None:
        self.content(now_s, kind).cycle = cyc

    def frame(self, rxd, now_s: float) -> None:
        packet = self.content(now_s, "data")
        self.counters["frames_received"] += 1
        if len(packet.frames) < MAX_FRAMES_PER_PACKET:
            packet.frames[rxd.frame] = rxd.data or b""

    def message(self, msg, now_s: float) -> bool:
        """$CAMSG: BAD_CRC and PACKET_TIMEOUT belong to the packet; other routine messages do not (False)."""
        text = msg.type.upper().replace(" ", "_")
        if text.startswith("BAD_CRC"):
            self.content(now_s).bad_frames += 1
            self.counters["frames_bad_crc"] += 1
            return True
        if text == "PACKET_TIMEOUT":
            self.content(now_s, "timeout")
            return True
        return False

    def stats(self, cst, now_s: float) -> None:
        """$CACST: the packet is complete."""
        if self._packet is None:
            self._packet = _Packet(now_s, now_s)
        self._to(RxInput.STATS)
        self._report(cst)

    def expire(self, now_s: float) -> None:
        if self._packet is not None and now_s >= self._packet.deadline:
            self._to(RxInput.TIMEOUT)
            self._report()

    def abort(self) -> None:
        self._to(RxInput.ABORT)
        if self._packet is not None:
            self._report()

    # --- the report --------------------------------------------------------------------------------------------------

    def _toa_utc_s(self, toa) -> float | None:
        if isinstance(toa, dt.datetime):
            return toa.timestamp()
        reference = self.utc_now()  # an MM1 $CACST gives only the time of day: take the day nearest the modem clock
        if toa is None or reference is None:
            return None
        seconds = toa.hour * 3600 + toa.minute * 60 + toa.second + toa.microsecond / 1e6
        day = reference - reference % 86400.0
        return min((day - 86400.0 + seconds, day + seconds, day + 86400.0 + seconds), key=lambda t: abs(t - reference))

    def _report(self, cst=None) -> None:
        """Report the packet being assembled (closed by `cst`, or incomplete without it)."""
        packet, self._packet = self._packet, None
        counters = self.counters
        counters["receptions"] += 1
        if cst is None:
            counters["receptions_incomplete"] += 1
        toa = self._toa_utc_s(cst.toa) if cst is not None else None
        clock = clock_status(cst.clock_mode, self.encoding, counters) if cst is not None else None
        unsynced_reason = _unsynced_reason(cst, clock, toa)
        synced = unsynced_reason is None
        if cst is not None and not synced:
            counters["toa_unsynced"] += 1
        header = cst if cst is not None else packet.cycle  # both carry src, dest and rate
        src, dest, rate = (header.src, header.dest, header.rate) if header is not None else (None, None, None)
        reference = toa if toa is not None else self.utc_now()
        frames = tuple(self._decode(number, packet.frames[number], reference, src) for number in sorted(packet.frames))
        stat = (lambda name: getattr(cst, name)) if cst is not None else (lambda name: None)
        kind = "timeout" if cst is not None and cst.mode == 2 else packet.kind
        cycle_toa = toa
        if packet.cycle is not None and not packet.frames and not packet.bad_frames and kind == "data":
            kind = "cycle_init"  # the header of a rate-0 cycle; its data packet follows
            self._cycle_init = (src, dest, toa, packet.detected_s)
        elif self._cycle_init is not None and packet.cycle is None:
            init_src, init_dest, init_toa, init_at = self._cycle_init
            if (init_src, init_dest) == (src, dest) and packet.detected_s - init_at <= self.rx_timeout_s:
                cycle_toa = init_toa
            self._cycle_init = None
        else:
            self._cycle_init = None
        self.emit(Reception(
            kind=kind, src=src, dest=dest, rate=rate, cycle_toa_utc_s=cycle_toa,
            ack_requested=bool(packet.cycle.ack) if packet.cycle is not None else False, frames=frames,
            messages=tuple(m for f in frames for m in f.messages), num_bad_frames=packet.bad_frames, complete=cst is not None,
            mode=stat("mode"), toa_utc_s=toa, clock=clock, synced=synced, unsynced_reason=unsynced_reason,
            snr_in_db=stat("snr_in"), snr_out_db=stat("snr_out"),
            snr_rss_db=stat("snr_rss"), spl_db=stat("spl"), doppler=stat("doppler"), psk_error=stat("psk_error"),
            packet_type=stat("packet_type"), detected_s=packet.detected_s, cst=cst))

    def _decode(self, number: int, data: bytes, reference_utc_s: float | None, src) -> RxFrame:
        """Every message of a frame. Bytes after the last decodable message are kept as `trailing` (an authentication
        tag looks like that: checking it is the receiver's business, with its key); a frame whose first message does
        not decode is undecodable."""
        messages: list[Decoded] = []
        rest, error = data, None
        if not any(data):
            error = "empty frame"
        elif reference_utc_s is None:
            error = "no UTC reference (no $CACST time of arrival, no clock report) to restore time fields"
        else:
            while rest and any(rest):
                try:
                    decoded = self.codec.decode_one(rest, now_s=reference_utc_s)
                except CodecError as exc:
                    if not messages:
                        error = str(exc)
                    break
                messages.append(decoded)
                rest = rest[decoded.size:]
        if error is not None:
            self.counters["frames_undecodable"] += 1
            self.emit(UndecodableFrame(src, number, data, error))
            return RxFrame(number, data, (), b"", error)
        self.counters["frames_decoded"] += 1
        self.counters["messages_decoded"] += len(messages)
        return RxFrame(number, data, tuple(messages), rest if any(rest) else b"", None)


__all__ = ["PacketAssembler", "clock_status", "MAX_FRAMES_PER_PACKET"]
