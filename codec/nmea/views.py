"""Typed views of sentences: one frozen dataclass per table layout (made by the registry), and `UnknownSentence`
for a well-formed sentence the table does not know. Every view has `known`, `sentence_name`, `layout_version`,
`extra_fields`, `anomaly` and `quirks`, so callers can treat them alike without isinstance checks.

A sentence carried inside another (`$CARBR` logs one, `$CAACM` relays one) is a `NestedSentence`: its text always,
and its own typed view when it can be read, so a malformed or unknown inner sentence never costs the outer record."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

from ..errors import NmeaError
from .sentence import Sentence


class SentenceView:
    """Base of every typed view. `known` is False only for `UnknownSentence`.

    `anomaly` is None for a record that matches its layout exactly; otherwise it says what was unusual about a
    record that could still be read without shifting any value (a firmware version newer than the table, whose
    extra trailing fields are kept in `extra_fields`, or a known firmware quirk).

    `quirks` names, as codes a counter can be keyed on, the known firmware quirks the record was read despite
    (`registry.TRAILING_EMPTY_FIELD`: one empty field past the layout, as in `$CACYC,0,1,2,2,1,0,*77`), so that a
    session can count them without parsing `anomaly`'s prose."""

    known: ClassVar[bool] = True


@dataclass(frozen=True)
class UnknownSentence(Sentence, SentenceView):
    """A well-formed sentence the table does not know: its raw fields, with the common view attributes."""

    known: ClassVar[bool] = False

    @property
    def sentence_name(self) -> str:
        return self.address

    @property
    def layout_version(self) -> None:
        return None

    @property
    def extra_fields(self) -> tuple[str, ...]:
        return ()

    @property
    def anomaly(self) -> None:
        return None

    @property
    def quirks(self) -> tuple[str, ...]:
        return ()

    @classmethod
    def of(cls, sentence: Sentence) -> "UnknownSentence":
        return cls(sentence.talker, sentence.sentence_id, sentence.fields, sentence.checksum_kind)


@dataclass(frozen=True)
class NestedSentence:
    """A sentence nested in another without its `$` and checksum: the logged sentence of `$CARBR`, the relayed
    command of `$CAACM`.

    `text` is always the nested text as it came, so nothing is lost when the inner sentence cannot be typed.
    `sentence` is its address and raw fields (None when the address itself is malformed). `view` is its typed view:
    a table view, or `UnknownSentence` for an address the table does not know; None when it could not be read, and
    then `error` is the typed error saying why (its `reason`, and the values it carries: a `FieldCountError`'s
    `count` and `expected`, a `FieldError`'s `field` and `raw`...). The outer record is read either way."""

    text: str
    sentence: Sentence | None
    view: SentenceView | None
    error: NmeaError | None = dataclasses.field(default=None, compare=False)  # exceptions compare by identity

    @property
    def typed(self) -> bool:
        """Whether the table knows the nested sentence and read it (`view` is a table view)."""
        return self.view is not None and self.view.known


def view_class(name: str, version: int | None, field_names: tuple[str, ...]) -> type:
    """The frozen dataclass for one layout: its fields in order, then the common view attributes."""
    suffix = f"_v{version}" if version is not None else ""
    spec = [(f, Any) for f in field_names] + [
        ("sentence_name", str, dataclasses.field(default=name)),
        ("layout_version", Any, dataclasses.field(default=version)),
        ("extra_fields", tuple, dataclasses.field(default=())),
        ("anomaly", Any, dataclasses.field(default=None)),
        ("quirks", tuple, dataclasses.field(default=())),
    ]
    return dataclasses.make_dataclass(name + suffix, spec, bases=(SentenceView,), frozen=True)
