"""The modem's configuration store: the MM1 three-letter parameters and, beside them, the MM2 dotted names.

A dotted name either aliases an MM1 parameter (`timing.syncnav` is `SNV`: one value, two names), holds its own
integer value (`uart1.bitrate`), or is a read-only fact about the modem (the `info` group: firmware version,
hardware, modem id, uptime). Queries (`$CCCFQ`) take one name, `ALL` (every name), `TOP` (the MM1 names) or a group:
any dotted prefix (`info`, `timing`, `psk.packet`). The table is in firmware_configs/modems/micromodem2.toml.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import HwsimError, ScenarioError


class NvramError(HwsimError):
    """A `$CCCFG` the modem refuses: `number` is the `$CAERR` CFG number (1 unknown, 2 read-only, 3 bad value)."""

    def __init__(self, number: int, message: str):
        super().__init__(message)
        self.number, self.message = number, message


@dataclass(frozen=True)
class Mm2Name:
    """One MM2 dotted name: an alias of an MM1 parameter, an integer of its own, or (read_only) a fact."""

    name: str
    alias: str | None = None
    default: int | str | None = None
    read_only: bool = False


class Nvram:
    """MM1 values (`defaults`) plus the MM2 names; `facts` supplies the read-only values when asked (they may change,
    like the uptime)."""

    def __init__(self, defaults: dict, mm2: tuple, facts):
        self.defaults = dict(defaults)
        self.mm2 = {entry.name: entry for entry in mm2}
        self.facts = facts
        self.reset()

    def reset(self) -> None:
        """Factory settings (`$CCCFG,ALL,0`)."""
        self.values = dict(self.defaults)
        self.own = {name: e.default for name, e in self.mm2.items() if e.alias is None and not e.read_only}

    # MM1 access as a mapping, for the modem's own use
    def __getitem__(self, name: str):
        return self.values[name]

    def get(self, name: str, default=None):
        return self.values.get(name, default)

    def __contains__(self, name: str) -> bool:
        return name in self.values or name in self.mm2

    def __len__(self) -> int:
        return len(self.values) + len(self.mm2)

    def value(self, name: str):
        entry = self.mm2.get(name)
        if entry is None:
            return self.values[name]
        if entry.read_only:
            return self.facts(name)
        if entry.alias is not None:
            return self.values[entry.alias]
        return self.own[name]

    def set(self, name: str, text: str) -> int:
        """Write one parameter; returns the value stored."""
        entry = self.mm2.get(name)
        if name not in self.values and entry is None:
            raise NvramError(1, f"Unknown parameter {name}")
        if entry is not None and entry.read_only:
            raise NvramError(2, f"Read-only parameter {name}")
        try:
            value = int(text)
        except ValueError:
            raise NvramError(3, f"Bad value {text!r} for {name}") from None
        if entry is None:
            self.values[name] = value
        elif entry.alias is not None:
            self.values[entry.alias] = value
        else:
            self.own[name] = value
        return value

    def query(self, name: str) -> list[tuple[str, object]]:
        """(name, value) pairs for a `$CCCFQ`: one name, ALL, TOP or a dotted group; [] if nothing matches."""
        if name == "ALL":
            names = sorted(self.values) + sorted(self.mm2)
        elif name == "TOP":
            names = sorted(self.values)
        elif name in self.values or name in self.mm2:
            names = [name]
        else:
            names = sorted(n for n in self.mm2 if n.startswith(name + "."))
        return [(n, self.value(n)) for n in names]


def load_mm2_names(raw: dict, path: str) -> tuple:
    """The `[mm2]` table of a modem file: `alias` (dotted name = MM1 name), `own` (dotted name = default integer),
    `info` (name = fact key, read-only: the value comes from the modem)."""
    entries = []
    for name, target in raw.get("alias", {}).items():
        if not isinstance(target, str):
            raise ScenarioError(path, f"mm2.alias.{name}", "must name an MM1 parameter")
        entries.append(Mm2Name(name, alias=target))
    for name, default in raw.get("own", {}).items():
        if not isinstance(default, int):
            raise ScenarioError(path, f"mm2.own.{name}", f"must be an integer, got {default!r}")
        entries.append(Mm2Name(name, default=default))
    for name in raw.get("info", []):
        entries.append(Mm2Name(f"info.{name}", read_only=True))
    for entry in entries:
        if "." not in entry.name:
            raise ScenarioError(path, f"mm2.{entry.name}", "an MM2 name is dotted (group.name)")
    return tuple(entries)


__all__ = ["Nvram", "NvramError", "Mm2Name", "load_mm2_names"]
