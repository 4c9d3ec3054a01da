from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codec.nmea import (
    TABLE, Checksum, ChecksumError, FdpFrame, FieldError, LineFramer, MalformedSentenceError, NestedSentence, Sentence,
    UnknownSentence, build,
    crc32_checksum, decode_clock_mode, format_sentence, parse, parse_typed, xor_checksum,
)

# The example sentences of the protocol notes (shared/docs/micromodem-protocol.md), copied into the checkout.
EXAMPLES = Path(__file__).resolve().parent / "data" / "micromodem_protocol_examples.txt"



def test_framer_accepts_every_line_ending_and_resynchronises_on_dollar():
    framer = LineFramer()
    lines = framer.feed(b"\x00\xff junk$CARXP,1*45\r\n$CATXF,2*56\n$CATXF,28*6E\r$CAREV,1")
    assert lines == ["$CARXP,1*45", "$CATXF,2*56", "$CATXF,28*6E"]
    assert framer.garbage_bytes == 7
    assert framer.feed(b"91605,AUV,3.9.4*19\r\n") == ["$CAREV,191605,AUV,3.9.4*19"]
    # A new '$' mid-line restarts the sentence (the partial one is counted, not glued on).
    assert framer.feed(b"$CAMPA,1,$CAMPA,1,2*5D\r\n") == ["$CAMPA,1,2*5D"]
    assert framer.restarted_lines == 1


def test_framer_feeds_byte_by_byte_like_all_at_once():
    stream = b"$CARXP,1*45\r\n\x13\x37$CAMPR,2,1,0.0101*7C\r\n"
    one = LineFramer()
    many = [line for byte in stream for line in one.feed(bytes([byte]))]
    assert many == LineFramer().feed(stream)


def test_framer_drops_overlong_lines_with_an_error_and_keeps_going():
    framer = LineFramer(max_line_bytes=8192)
    lines = framer.feed(b"$CARXD," + b"a" * 9000 + b"\r\n$CARXP,1*45\r\n")
    assert lines == ["$CARXP,1*45"]
    errors = framer.pop_errors()
    assert framer.dropped_lines == 1 and "longer than 8192" in str(errors[0])
    # A 256-byte frame's $CARXD (about 530 characters) passes.
    long_ok = format_sentence(build("CARXD", src=1, dest=2, ack=0, frame=1, data=bytes(256)))
    assert framer.feed(long_ok.encode() + b"\r\n") == [long_ok]


def test_checksums_xor_case_insensitive_and_crc32():
    assert parse("$CAMUA,1,2,1fab*20").fields[-1] == "1fab"
    assert parse("$caerr".upper() + ",163553,NMEA,12,Unknown command*4b").sentence_id == "ERR"
    body = "CAMPR,2,1,0.0101"
    crc_line = f"${body}*{crc32_checksum(body):08x}"
    assert parse(crc_line).checksum_kind == "crc32"
    assert xor_checksum(body) == 0x7C
    with pytest.raises(ChecksumError, match="does not match"):
        parse("$CAMPR,2,1,0.0101*7D")
    with pytest.raises(ChecksumError, match="'7' is not 2 \\(XOR\\) or 8"):
        parse("$CAMPR,2,1,0.0101*7")


def test_missing_checksum_only_where_allowed():
    with pytest.raises(ChecksumError, match="missing") as info:
        parse("$CCCFG,SRC,1")
    assert info.value.line == "$CCCFG,SRC,1"
    assert parse("$CCCFG,SRC,1", Checksum.ALLOW_MISSING).fields == ("SRC", "1")


@pytest.mark.parametrize("line,error", [
    ("CARXP,1*45", MalformedSentenceError),
    ("$CA,1*00", MalformedSentenceError),
    ("$carxp,1*45", MalformedSentenceError),
    ("$CARXP,1\x07*45", MalformedSentenceError),
    ("$CARXP*1*45", MalformedSentenceError),
])
def test_malformed_lines_raise_with_the_line(line, error):
    with pytest.raises(error) as info:
        parse(line)
    assert info.value.line == line


def test_unknown_sentences_get_the_typed_unknown_view():
    body = "CAXYZ,1,,abc"
    view = parse_typed(f"${body}*{xor_checksum(body):02X}")
    assert isinstance(view, UnknownSentence) and isinstance(view, Sentence)  # Sentence stays its base
    assert (view.known, view.sentence_name, view.fields, view.layout_version, view.anomaly) == (False, "CAXYZ", ("1", "", "abc"), None, None)
    assert parse_typed("$CARSP,0,1,0*4E").known  # the table knows $CARSP now


def test_typed_fields_of_known_sentences():
    cst = parse_typed("$CAXST,7,20250606,230103.000935,3,0,200,5000,25000,1,0,1,0,0,1,5,2,25000*53")
    assert type(cst).__name__ == "CAXST_v7" and cst.time.microsecond == 935 and cst.carrier_actual == 25000
    tta = parse_typed("$SNTTA,0.0733,0.0416,,,014524.00*5C")
    assert (tta.travel_time_a, tta.travel_time_c, tta.time.minute) == (0.0733, None, 45)
    tmg = parse_typed("$CATMG,2014-12-05T19:40:11Z,GPS,EXT*7E")
    assert (tmg.time.year, tmg.clock_source, tmg.pps_source) == (2014, "GPS", "EXT")
    mua = parse_typed("$CAMUA,1,2,1fab*20")
    assert mua.data == 0x1FAB
    v0 = parse_typed(format_sentence(Sentence("CA", "XST", ("20140529", "195047.2783", "3", "0", "200", "5000", "25000", "2",
                                                                "0", "0", "0", "0", "2", "3", "0"))))
    assert v0.layout_version == 0 and v0.date.day == 29


def test_field_errors_name_sentence_and_field():
    with pytest.raises(FieldError) as info:
        parse_typed("$CADRQ,134351,1,x,0,32,1*" + f"{xor_checksum('CADRQ,134351,1,x,0,32,1'):02X}")
    assert info.value.sentence == "CADRQ" and info.value.field == "dest" and info.value.raw == "x"
    short = "CACST,6,0"
    with pytest.raises(FieldError, match="CACST v6: 2 fields, but its layouts have 30"):
        parse_typed(f"${short}*{xor_checksum(short):02X}")


def _doc_examples():
    lines = EXAMPLES.read_text().splitlines()
    return sorted(line for line in lines if line.startswith("$"))


def test_every_example_in_the_protocol_notes_parses_or_fails_for_its_checksum():
    examples = _doc_examples()
    assert len(examples) >= 15
    good = bad = 0
    for line in examples:
        body, tail = line[1:].rsplit("*", 1)
        if int(tail, 16) == xor_checksum(body):
            typed = parse_typed(line)
            address = body.split(",")[0]
            assert (address in TABLE) == typed.known, line
            good += 1
        else:
            with pytest.raises(ChecksumError):
                parse(line)
            bad += 1
    assert good >= 12 and bad >= 1  # the $SNPNT example is printed with a wrong checksum (noted "chk bad")


def test_clock_mode_in_both_encodings():
    enum3 = decode_clock_mode(3, "enum")
    assert enum3.pps_synced and enum3.clock_good
    ext = decode_clock_mode(0b01111, "bitfield")  # GPS clock, EXT PPS
    assert (ext.rtc_source, ext.pps_source, ext.pps_synced) == ("GPS", "EXT", True)
    assert decode_clock_mode(6, "bitfield").pps_source == "RTC" and not decode_clock_mode(6, "bitfield").pps_synced
    with pytest.raises(FieldError):
        decode_clock_mode(7, "enum")


def _value_strategy(field):
    import datetime as dt

    kind = field.type
    if kind in ("int", "clock_mode"):
        low = -10**6 if field.min is None else int(field.min)
        return st.integers(low, 10**9 if field.max is None else int(field.max))
    if kind == "float":
        places = field.decimals if field.decimals is not None else 6
        return st.integers(-10**7, 10**7).map(lambda n: round(n / 10**places, places))
    if field.name == "type":  # the command-ping types (the $CACMA layout is told apart by them)
        return st.sampled_from(["PNG", "PNR"])
    if field.name == "supplied_cksum":  # empty or two hex digits (UG p.20)
        return st.sampled_from(["1A", "00", "ff"])
    if kind == "str":
        if field.values:
            return st.sampled_from(field.values)
        return st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126, blacklist_characters=",*$"), min_size=1, max_size=12)
    if kind == "rest":  # free text: commas and inner spaces allowed, no '*', nothing to strip at the ends
        return st.from_regex(r"[A-Za-z0-9$()][A-Za-z0-9 ,.:$()-]{0,20}[A-Za-z0-9)]", fullmatch=True)
    if kind == "sentence":
        return st.builds(lambda a, f: Sentence(a[:2], a[2:], tuple(f), "none"), st.sampled_from(["CAREV", "CCXSB", "SNTTA"]),
                         st.lists(st.from_regex(r"[0-9A-Za-z.;]{0,6}", fullmatch=True), max_size=5))
    if kind == "int_list":
        return st.lists(st.integers(-10**6, 10**9), min_size=1, max_size=5).map(tuple)
    if kind == "fdp_frames":
        frame = st.one_of(st.binary(max_size=12).map(lambda d: FdpFrame(True, len(d), d)),
                          st.integers(0, 64).map(lambda n: FdpFrame(False, n, None)))
        return st.lists(frame, min_size=1, max_size=4).map(tuple)
    if kind == "hex":
        return st.binary(min_size=1, max_size=40)
    if kind == "hexint":
        return st.integers(0, 0x1FFF)
    digits = field.decimals or 0
    micro = st.integers(0, 10**digits - 1).map(lambda n: n * 10 ** (6 - digits)) if digits else st.just(0)
    if kind == "hhmmss":
        return st.builds(lambda h, m, s, u: dt.time(h, m, s, u), st.integers(0, 23), st.integers(0, 59), st.integers(0, 59), micro)
    if kind == "date":
        return st.dates(dt.date(1971, 1, 1), dt.date(2099, 12, 31))
    return st.builds(lambda d, u: d.replace(microsecond=u, tzinfo=dt.timezone.utc),
                     st.datetimes(dt.datetime(1971, 1, 1), dt.datetime(2099, 1, 1)), micro)


LAYOUTS = [(name, version, layout) for name, spec in sorted(TABLE.items()) for version, layout in spec.layouts.items()]


@pytest.mark.parametrize("name,version,layout", LAYOUTS, ids=[f"{n}-v{v}" for n, v, _ in LAYOUTS])
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_format_parse_round_trip_for_every_table_sentence(name, version, layout, data):
    values = {}
    for field in layout.fields:
        if field.name == "version":
            continue
        if field.optional and data.draw(st.booleans()):
            values[field.name] = None
        else:
            values[field.name] = data.draw(_value_strategy(field))
    line = format_sentence(build(name, version, **values))
    typed = parse_typed(line)
    assert typed.sentence_name == name and typed.layout_version == version
    for key, value in values.items():
        read = getattr(typed, key)
        if isinstance(read, NestedSentence):  # a nested sentence reads back as its Sentence plus a typed view
            assert read.text == ",".join((value.address,) + value.fields), key
            read = read.sentence
        assert read == value, key
