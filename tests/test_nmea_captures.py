"""Sentences as real Micro-Modems write them, quoted in the Micromodem-2 User's Guide v1.7 (UG, page numbers are
the guide's) and in 2025 MM2 fw 3.x captures (SPUR: MarineRoboticsGroup/multi-spurdog nmea_utils.py), and the
parser behaviours they need: table entries, a `$` inside a field, field counts, number syntax, error messages."""

import datetime as dt

import pytest

from codec.errors import NestingTooDeepError
from codec.nmea import (
    TRAILING_EMPTY_FIELD, ChecksumError, FdpFrame, FieldCountError, FieldError, LineFramer, MalformedSentenceError,
    UnknownTalkerError, interpret, parse, parse_typed, xor_checksum,
)
from codec.nmea.registry import MAX_NESTING

UTC = dt.timezone.utc


def line(body: str) -> str:
    return f"${body}*{xor_checksum(body):02X}"


# --- 1. table entries for what real firmware writes -------------------------------------------------------------

def test_sweep_echo_and_nav_matched_filter():
    sweep = parse_typed("$CARSP,0,1,0*4E")  # UG p.25
    assert (sweep.sentence_name, sweep.rxsig, sweep.txsig, sweep.timeout) == ("CARSP", 0, 1, 0)
    mfd = parse_typed("$SNMFD,01,1393,0154,0904*56")  # UG p.53, zero-padded numbers
    assert (mfd.channel, mfd.mfd_peak, mfd.mfd_power, mfd.mfd_ratio) == (1, 1393, 154, 904)


def test_fdp_reception_gives_the_frames_bytes():
    rdp = parse_typed("$CARDP,0,1,1,0,0,1;8;0001020304050607;,*6A")  # UG p.117: trailing ';' and an empty field 7
    assert (rdp.src, rdp.dest, rdp.rate, rdp.ack) == (0, 1, 1, 0)
    assert rdp.mini_frames == (FdpFrame(True, 8, bytes(range(8))),) and rdp.data_frames is None
    failed = parse_typed(line("CARDP,0,1,5,0,0,,1;4;deadbeef;0;256;"))  # a data frame that failed its CRC has no data
    assert failed.data_frames == (FdpFrame(True, 4, bytes.fromhex("deadbeef")), FdpFrame(False, 256, None))
    base64 = parse_typed(line("CARDP,0,1,1,0,0,1;4;3q2+7w==,"))  # recv.base64data=1 writes base64
    assert base64.mini_frames[0].data == bytes.fromhex("deadbeef")
    with pytest.raises(FieldError, match="neither 3 bytes"):
        parse_typed(line("CARDP,0,1,1,0,0,1;3;00,"))


def test_command_pings_in_both_firmware_orders():
    reply = parse_typed("$CACMR,PNR,2025-05-29T15:09:05.461473,1,0,0.001997,6.3,7.65,1,0,*41")  # SPUR
    assert (reply.type, reply.src, reply.dest, reply.owtt, reply.snr_out, reply.timing) == ("PNR", 1, 0, 0.001997, 7.65, None)
    assert reply.time == dt.datetime(2025, 5, 29, 15, 9, 5, 461473, tzinfo=UTC)
    new = parse_typed("$CACMA,PNG,2025-07-01T01:32:18.877616,1,0,32.0,8.29,1,0,0*73")  # fw >= 3.0.0: type first
    old = parse_typed("$CACMA,2025-03-17T17:16:29.639994,PNG,0,1,56.7,6.62,3,0,0*74")  # before 3.0.0: time first
    assert (new.layout_version, new.type, new.src, new.snr_in) == (3, "PNG", 1, 32.0)
    assert (old.layout_version, old.type, old.src, old.snr_in) == (2, "PNG", 0, 56.7)
    assert parse_typed("$CACMD,PNG,0,1,1,0,3*22").num_bytes == 3


def test_fdp_with_separate_rates():
    rfp = parse_typed("$CARFP,2025-07-01T02:39:55.437363,0,1,3,1,-1,0,0,1;5;08010306ff,1;2;4232,*0E")  # SPUR
    assert (rfp.src, rfp.dest, rfp.mini_rate, rfp.data_rate) == (1, 3, 1, -1)
    assert rfp.modem_mini_frames[0].data == bytes.fromhex("08010306ff") and rfp.mini_frames[0].data == b"B2"


def test_passthrough_keeps_its_dollar_and_commas():
    boot = parse_typed("$CAPST,2,0,0,0,,CSAC($Rev: 16967 $)*00")  # UG p.119: firmware 2.0.18841 and older
    assert (boot.layout_version, boot.target_ports, boot.supplied_cksum, boot.string) == (0, 2, None, "CSAC($Rev: 16967 $)")
    relayed = parse_typed(line("CAPST,10,0,0,0,0,,PUBX,40,GLL,0,0,0,0,0,0"))  # UG p.124, with append_CRLF
    assert (relayed.layout_version, relayed.append_crlf, relayed.string) == (1, 0, "PUBX,40,GLL,0,0,0,0,0,0")


def test_log_retrieval_types_the_logged_sentence():
    logged = parse_typed("$CARBR,0,5,2013-08-23T19:14:35Z,15,CACST,6,0,20130823191433.543886,3,836,29,0361,0150,40,"
                         "00,00,00,00,-1,-01,-01,0,5,1,0,150,69.4,33.0,-100,-30.0,-01,0.0,00,10000,2000*34")  # UG p.118
    assert (logged.finished, logged.number, logged.category) == (0, 5, 15)
    assert logged.time == dt.datetime(2013, 8, 23, 19, 14, 35, tzinfo=UTC)
    inner = logged.logged.view
    assert logged.logged.typed and logged.logged.error is None and logged.anomaly is None
    assert (inner.sentence_name, inner.layout_version, inner.src, inner.dest, inner.snr_in) == ("CACST", 6, -1, -1, 69.4)
    assert logged.logged.text.startswith("CACST,6,0,20130823191433.543886,3,836,") and logged.logged.text.endswith(",2000")
    assert interpret(logged.logged.sentence) == inner  # the raw nested sentence is there too
    last = parse_typed("$CARBR,1,0,,,*6D")
    assert (last.finished, last.time, last.category, last.logged) == (1, None, None, None)
    assert parse_typed("$CARBR,0,9,2013-08-23T19:14:40Z,2,CCRBR,1,0,0,0,0*06").logged.view.filter == 0  # a host command
    relayed = parse_typed("$CAACM,6,3,1,CCXSB,1,1,10,5,0*18").command  # UG p.120: the other nesting sentence
    assert (relayed.text, relayed.view.sentence_name, relayed.typed) == ("CCXSB,1,1,10,5,0", "CCXSB", False)


LOG = "CARBR,0,7,2013-08-23T19:14:36Z,15,"


@pytest.mark.parametrize("nested,error,detail", [
    ("CAXYZ,1,,abc", None, None),  # unknown to the table: its raw fields, as UnknownSentence
    ("CACYC,0,1,2", FieldCountError, "CACYC: 3 fields, but its layouts have 6"),  # truncated when logged
    ("CAMPR,2,1,fast", FieldError, "CAMPR.travel_time: 'fast' is not a valid float"),
    ("ZZMPR,2,1,0.0101", UnknownTalkerError, "talker 'ZZ'"),
    ("CA,1,2", MalformedSentenceError, "address 'CA' is not"),
])
def test_a_logged_sentence_that_cannot_be_typed_keeps_its_text_and_says_why(nested, error, detail):
    view = parse_typed(line(LOG + nested))
    assert (view.sentence_name, view.number, view.logged.text, view.logged.typed) == ("CARBR", 7, nested, False)
    if error is None:
        assert view.logged.view.fields == ("1", "", "abc") and view.logged.error is None and view.anomaly is None
        return
    assert view.logged.view is None and isinstance(view.logged.error, error) and detail in view.logged.error.reason
    assert view.anomaly == f"logged: the nested sentence is kept as text ({view.logged.error.reason})"
    assert (view.logged.sentence is None) == issubclass(error, MalformedSentenceError)
    if error is FieldCountError:
        assert (view.logged.error.count, view.logged.error.expected) == (3, (6,))


def test_a_logged_sentence_with_the_trailing_empty_field_quirk_is_typed_with_it():
    view = parse_typed(line(LOG + "CACYC,0,1,2,2,1,0,"))
    assert view.logged.typed and view.logged.view.quirks == (TRAILING_EMPTY_FIELD,) and view.logged.view.rate == 2


def test_sentences_nested_without_end_are_typed_to_a_bound_and_kept_as_text_below():
    text = "CAREV,163802,AUV,3.9.4"
    for _ in range(MAX_NESTING + 2):
        text = LOG + text
    view = parse_typed(line(text))
    levels = []
    while view is not None and view.sentence_name == "CARBR":
        levels.append(view.logged)
        view = view.logged.view
    assert len(levels) == MAX_NESTING + 1
    assert isinstance(levels[-1].error, NestingTooDeepError) and levels[-1].error.limit == MAX_NESTING
    assert levels[-1].sentence.address == "CARBR" and levels[-1].text.endswith("CAREV,163802,AUV,3.9.4")


@pytest.mark.parametrize("capture,name", [
    ("$CAACM,6,3,1,CCXSB,1,1,10,5,0*18", "CAACM"),  # UG p.120
    ("$CACFH,BND,1,0,3,3*2A", "CACFH"),  # UG p.69
    ("$SNCFR,-117,-116,-116,-116,-112,-88,-111,-115,-115,-113,-115,-115,-115,-111*7F", "SNCFR"),  # UG p.60
    ("$CADOP,0.0*5B", "CADOP"),  # UG p.67
    ("$SNTTA,-0.0005,,,,150347.00*6C", "SNTTA"),  # UG p.53
    ("$CACST,6,0,20131008181917.655045,3,1539,25,0384,0150,141,01,01,01,01,1,000,001,0,5,1,0,150,49.2,26.4,-100,"
     "-23.4,-01,1.1,-6,900,0025*60", "CACST"),  # UG p.117
])
def test_more_guide_captures_are_typed(capture, name):
    view = parse_typed(capture)
    assert view.known and view.sentence_name == name and view.anomaly is None


def test_firmware_update_replies_have_six_character_addresses():
    assert parse_typed(line("UPDATA,512")).num_bytes == 512  # UG p.97
    done = parse_typed(line("UPDONE,Update Complete,Rebooting, please wait"))  # UG p.98
    assert (done.status, done.message) == ("Update Complete", "Rebooting, please wait")
    with pytest.raises(MalformedSentenceError):
        parse(line("CAREVX,1"))  # only the UP talker has 4-letter ids


def test_baseband_dumps_come_without_a_checksum():
    assert parse_typed("$CABBD,2,0001ffff").data == bytes.fromhex("0001ffff")  # UG p.59: no checksum
    with pytest.raises(ChecksumError, match="missing"):
        parse("$CABDD,1,34,4,0001ffff")  # the newer dump has one (UG p.68)


# --- 2. a '$' inside a field ----------------------------------------------------------------------------------

def test_framer_keeps_a_line_whose_field_holds_a_dollar():
    framer = LineFramer()
    assert framer.feed(b"$CAPST,2,0,0,0,,CSAC($Rev: 16967 $)*00\r\n") == ["$CAPST,2,0,0,0,,CSAC($Rev: 16967 $)*00"]
    assert framer.restarted_lines == 0
    relay = line("CAPST,3,0,0,0,0,,$GPZDA,123456.00,01,02,2020,00,00")  # an inner '$' that looks like a sentence
    assert framer.feed(relay.encode() + b"\r\n") == [relay]


def test_framer_still_resynchronises_on_a_truncated_line():
    framer = LineFramer()
    # A truncated line followed by a whole one: the first '$' whose line verifies is the second.
    assert framer.feed(b"$CAMPA,1,$CAMPA,1,2*5D\r\n") == ["$CAMPA,1,2*5D"]
    assert framer.restarted_lines == 1
    # Without any valid checksum the last sentence start wins, as before (a resynchronising reader).
    assert framer.feed(b"$CCCFG,SR$CCCFG,SRC,1\n") == ["$CCCFG,SRC,1"]
    # Byte by byte gives the same lines.
    stream = b"$CAPST,2,0,0,0,,CSAC($Rev: 16967 $)*00\r\n$CAMPA,1,$CAMPA,1,2*5D\r\n"
    bytewise = LineFramer()
    assert [x for b in stream for x in bytewise.feed(bytes([b]))] == LineFramer().feed(stream)


# --- 3. field counts -------------------------------------------------------------------------------------------

V0_CST = "0,223413.0000,0,1440,25,0175,0166,75,01,01,01,03,1,007,006,0,3,3,0,146,03,04,-100,-1,000,-1.2,45,10000,2000"


def test_v0_receive_statistics_of_every_real_length_read_right():
    # GOBY's mm_driver.proto quotes this 29-field v0 record; older MM1 firmware wrote 26 or 27 (PYAO cyclestats).
    full = parse_typed(line("CACST," + V0_CST))
    assert (full.layout_version, full.src, full.dest, full.doppler, full.carrier, full.bandwidth) == (0, 7, 6, -1.2, 10000, 2000)
    fields = V0_CST.split(",")
    assert parse_typed(line("CACST," + ",".join(fields[:27]))).noise_stddev == 45
    assert parse_typed(line("CACST," + ",".join(fields[:26]))).noise_stddev is None


def test_a_fused_v0_record_is_refused_not_read_shifted():
    fields = V0_CST.split(",")
    fused = fields[:22] + [fields[22] + fields[23]] + fields[24:]  # "-100" and "-1" run together: 28 fields
    with pytest.raises(FieldCountError, match="CACST v0: 28 fields, but its layouts have 26 or 27 or 29") as info:
        parse_typed(line("CACST," + ",".join(fused)))
    assert (info.value.count, info.value.expected) == (28, (26, 27, 29))


def test_too_many_fields_are_refused_too():
    with pytest.raises(FieldCountError, match="CARSP: 4 fields"):
        parse_typed(line("CARSP,0,1,0,0"))
    v6 = "CACST,6,0,20131008181917.655045,3,1539,25,0384,0150,141,01,01,01,01,1,000,001,0,5,1,0,150,49.2,26.4,-100,-23.4,-01,1.1,-6,900,0025"
    with pytest.raises(FieldCountError, match="CACST v6: 31 fields"):
        parse_typed(line(v6 + ",7"))
    with pytest.raises(FieldCountError, match="CAMPR: 2 fields"):
        parse_typed(line("CAMPR,2,1"))


def test_a_real_cycle_echo_with_a_trailing_empty_field_is_read_as_a_quirk():
    # From a real modem log: one empty field after the six of $CACYC. Every value is where the layout puts it.
    cyc = parse_typed("$CACYC,0,1,2,2,1,0,*77")
    assert (cyc.src, cyc.dest, cyc.rate, cyc.ack, cyc.num_frames) == (1, 2, 2, 1, 0)
    assert cyc.quirks == (TRAILING_EMPTY_FIELD,) and cyc.extra_fields == ()
    assert cyc.anomaly == "field 7 is empty and past the 6-field layout (a firmware quirk): ignored"
    assert parse_typed(line("CACYC,0,1,2,2,1,0")).quirks == ()  # the same record without it is no quirk
    # A v0 $CACST of 29 fields plus an empty one is the same quirk; 27 plus an empty one is the fused count 28.
    assert parse_typed(line("CACST," + V0_CST + ",")).quirks == (TRAILING_EMPTY_FIELD,)
    with pytest.raises(FieldCountError, match="28 fields"):
        parse_typed(line("CACST," + ",".join(V0_CST.split(",")[:27]) + ","))


@pytest.mark.parametrize("body,message", [
    ("CACYC,0,1,2,2,1,0,,", r"CACYC: 8 fields, but its layouts have 6 \(2 fields past the layout; only a single trailing empty"),
    ("CACYC,0,1,2,2,1,0,5", r"CACYC: 7 fields, but its layouts have 6 \(field 7 past the layout is '5', not empty\)"),
    ("CACYC,0,1,2,2,1", r"CACYC: 5 fields, but its layouts have 6: "),
])
def test_other_field_count_mismatches_stay_errors_that_say_why(body, message):
    with pytest.raises(FieldCountError, match=message) as info:
        parse_typed(line(body))
    assert (info.value.count, info.value.expected) == (len(body.split(",")) - 1, (6,))


def test_a_newer_firmware_version_is_read_and_marked_anomalous():
    # $CAXST v8 appends the power-amplifier level (PYA3): read with the v7 layout, the extra field kept and flagged.
    xst = parse_typed(line("CAXST,8,20250606,230117.336548,3,0,200,5000,25000,1,0,0,0,0,8,5,28,25000,3"))
    assert (xst.layout_version, xst.carrier_actual, xst.extra_fields) == (7, 25000, ("3",))
    assert "layout version 8 is not in the table" in xst.anomaly
    # Fewer fields than even the older layout has: refused.
    with pytest.raises(FieldCountError):
        parse_typed(line("CAXST,8,20250606,230117.336548,3,0,200"))


# --- 4. number syntax ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("body,field", [
    ("CAMPR,1_000,1,0.0101", "src"),
    ("CAMPR,+5,1,0.0101", "src"),
    ("CAMPR,0x1f,1,0.0101", "src"),
    ("CAMPR,2,1,1e-2", "travel_time"),
    ("CAMPR,2,1,inf", "travel_time"),
    ("CAMPR,2, 1,0.0101", "dest"),
    ("CARXD,1,2,0,1,de ad", "data"),
    ("CAMUA,1,2,0x1f", "data"),
])
def test_number_syntax_no_modem_writes_is_refused(body, field):
    with pytest.raises(FieldError) as info:
        parse_typed(line(body))
    assert info.value.field == field


def test_sub_second_digits_are_kept_to_the_microsecond_or_refused_alike():
    assert parse_typed(line("CADRQ,134351.123456,1,4,0,32,1")).time == dt.time(13, 43, 51, 123456)
    assert parse_typed(line("CATMQ,2014-12-05T19:40:11.123456Z,GPS,EXT")).time.microsecond == 123456
    assert parse_typed(line("CADRQ,134351.1234560,1,4,0,32,1")).time.microsecond == 123456  # trailing zeros only
    for body in ("CADRQ,134351.1234567,1,4,0,32,1", "CATMQ,2014-12-05T19:40:11.1234567Z,GPS,EXT",
                 "CACST,6,0,20140529195037.6097471,3,11385,0,0,0,0,0,0,0,0,2,1,2,0,3,0,0,0,0,0,0,0,0,0,0,25000,5000"):
        with pytest.raises(FieldError, match="finer than a microsecond"):
            parse_typed(line(body))
    # 23:59:59.9999995 used to round into the next second and drop the fraction; now it is refused.
    with pytest.raises(FieldError):
        parse_typed(line("CADRQ,235959.9999995,1,4,0,32,1"))


# --- 6. error messages show what was found ---------------------------------------------------------------------

def test_errors_show_the_checksum_address_and_talker_found():
    with pytest.raises(ChecksumError, match="checksum 7D does not match computed 7C") as info:
        parse("$CAMPR,2,1,0.0101*7D")
    assert (info.value.found, info.value.expected) == ("7D", "7C")
    with pytest.raises(ChecksumError, match="'7G' is not 2"):
        parse("$CAMPR,2,1,0.0101*7G")
    with pytest.raises(MalformedSentenceError, match="address 'CAMP' is not"):
        parse("$CAMP,2,1*00")
    with pytest.raises(UnknownTalkerError, match="talker 'ZZ'") as info:
        parse(line("ZZMPR,2,1,0.0101"))
    assert info.value.talker == "ZZ"
    with pytest.raises(MalformedSentenceError, match="this line with 'C'"):
        parse("CARXD,4,6,1,1,00*3D")  # UG p.17 prints its example without the '$'
