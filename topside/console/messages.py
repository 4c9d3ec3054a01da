"""The environment messages the console sends, built and checked before anything is sent.

`prepare_*` build the values of one message (without its sequence and time, which are fixed only at `send`), encode
them once strictly, and decode that frame again, so that the operator sees the exact numbers the vehicle will
apply: weights quantised to the schema's 0.001 m/s, offsets to 0.01 m/s. `finalize` makes the frame that leaves.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

from codec.bits import Authenticator, Codec
from codec.errors import CodecError
from codec.messages import load_project_messages

from codec.bits import KeyFileError, read_key as read_key_file

from .errors import ConsoleError

# Micro-Modem 2 rate 0 (FSK): one 32-byte frame per packet at 80 bit/s, the most robust rate (UG p.43 Table 5);
# every environment message fits it with the authentication tag (codec/messages/environment.toml).
RATE = 0
FRAME_BYTES = 32
FRAMES = 1
BITS_PER_S = 80.0
PROBE_S = 0.3  # probe and header before the data of each packet


@dataclass(frozen=True)
class Prepared:
    """One environment message ready to be sent: its values (sequence and time still open) and what it will cost."""

    name: str
    values: dict
    summary: str
    quantised: dict = field(default_factory=dict)  # what the vehicle will decode, e.g. {"weights": [...]}
    size_bytes: int = 0
    authenticated: bool = False

    @property
    def airtime_s(self) -> float:
        return PROBE_S + 8.0 * FRAME_BYTES / BITS_PER_S

    def describe(self) -> dict:
        return {"message": self.name, "summary": self.summary, "values": self.values, "quantised": self.quantised,
                "size_bytes": self.size_bytes, "frame_bytes": FRAME_BYTES, "rate": RATE, "frames": FRAMES,
                "authenticated": self.authenticated, "airtime_s": round(self.airtime_s, 1)}


def read_key(path) -> bytes:
    """The shared key file, read exactly as the vehicle reads it (`codec.bits.read_key`)."""
    try:
        return read_key_file(path)
    except KeyFileError as exc:
        raise ConsoleError(str(exc)) from None


class MessageBuilder:
    """Encodes the project's messages; signs outgoing ones when a key is configured."""

    def __init__(self, key: bytes | None = None):
        schemas = load_project_messages()
        self.plain = Codec(schemas)
        self.key = key
        self.signing = Codec(schemas, Authenticator(key)) if key else None
        self.verifying = Codec(schemas, Authenticator(key)) if key else None  # its own replay guard

    def _prepare(self, name: str, values: dict, summary: str, quantised_keys: Sequence[str]) -> Prepared:
        probe = dict(values, sequence=0, time=0.0)
        try:
            frame = self.plain.encode(name, probe)  # strict: an out-of-range value is refused here, not at sea
            decoded = self.plain.decode(frame, now_s=0.0)
        except CodecError as exc:
            raise ConsoleError(f"cannot build {name}: {exc}") from None
        size = len(frame) + (self.signing.authenticator.tag_bytes if self.signing else 0)
        if size > FRAME_BYTES:
            raise ConsoleError(f"{name} takes {size} bytes, more than one {FRAME_BYTES}-byte rate-{RATE} frame")
        quantised = {k: decoded.values.get(k, []) for k in quantised_keys}
        return Prepared(name, values, summary, quantised, size, self.signing is not None)

    def weight_wire_bounds(self) -> tuple[float, float]:
        """(min, max) of EofWeight.weight in m/s, as the schema declares them: the only weights EnvironmentUpdate
        can carry. Read from the schema, not repeated, so a wider field in environment.toml widens the check."""
        schema = self.plain.schema("EofWeight")
        field_def = next(f for f in schema.fields if f.name == "weight")
        return float(field_def.codec.low), float(field_def.codec.high)

    def prepare_update(self, eof_set_id: int, weights: Sequence[float], summary: str) -> Prepared:
        """Every EOF of the set gets a weight (unused ones 0), so no weight of an earlier update survives."""
        listed = [{"index": k + 1, "weight": float(w)} for k, w in enumerate(weights)]
        return self._prepare("EnvironmentUpdate", {"eof_set_id": int(eof_set_id), "weights": listed}, summary, ["weights"])

    def prepare_select(self, eof_set_id: int, summary: str) -> Prepared:
        return self._prepare("EnvironmentSelect", {"eof_set_id": int(eof_set_id)}, summary, [])

    def prepare_base_offset(self, eof_set_id: int, offsets: dict[int, float], summary: str) -> Prepared:
        listed = [{"level": int(level), "offset": float(value)} for level, value in sorted(offsets.items())]
        return self._prepare("EnvironmentBaseOffset", {"eof_set_id": int(eof_set_id), "offsets": listed}, summary, ["offsets"])

    def finalize(self, prepared: Prepared, sequence: int, time_s: float) -> bytes:
        """The frame that leaves: values with `sequence` and the issue time, signed when a key is configured."""
        codec = self.signing or self.plain
        return codec.encode(prepared.name, dict(prepared.values, sequence=sequence, time=time_s))

    def decode_received(self, data: bytes, now_s: float):
        """Decode what the modem received: a list of `Decoded`, and whether a valid tag covered them.

        With a key, a signed frame is verified; an unsigned frame (e.g. from a vehicle that does not sign its
        VehicleStatus) is still decoded but reported as unauthenticated, so the operator can tell the two apart.
        """
        if self.verifying is not None:
            try:
                return self.verifying.decode_all(data, now_s=now_s), True
            except CodecError:
                pass
        # Unverified: only the first message, since a tag we cannot check would read as another message.
        return [self.plain.decode_one(data, now_s=now_s)], False
