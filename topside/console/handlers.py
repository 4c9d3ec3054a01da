"""The handlers of the command table: `handler(console, words) -> Result`. TDA commands first, then sending.

The TDA (`topside.tda`) is imported inside the handlers, so `help`, `status` and `link` start instantly.
"""

from __future__ import annotations

import time
from pathlib import Path

from .errors import AckTimeout, ConsoleError, LinkError, NotReadyError, Quit, Rejected, UnsendableRow, UsageError
from .messages import RATE, Prepared
from . import render
from .render import Result, wrap


def _result(*args, **kwargs) -> Result:
    return Result(*args, **kwargs)


def _no_args(words: list[str], usage: str) -> None:
    if words:
        raise UsageError(f"usage: {usage} (no arguments, got {' '.join(words)!r})")


def _int(text: str, what: str, low: int | None = None, high: int | None = None) -> int:
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"{what} must be a whole number, got {text!r}") from None
    if (low is not None and value < low) or (high is not None and value > high):
        raise UsageError(f"{what} must be in {low}..{high}, got {value}")
    return value


# --- the TDA: cast, mode, rank, sets, show, plot ----------------------------------------------------------------------

def _tda_errors(handler):
    """A TDA error (a bad file line, too few depths, a cancelled ranking) becomes one console error line."""

    def wrapped(console, words):
        from topside.tda.errors import RankingCancelled, TdaError

        try:
            return handler(console, words)
        except RankingCancelled as exc:
            raise ConsoleError(f"interrupted: {exc}") from None
        except TdaError as exc:
            raise ConsoleError(str(exc)) from None

    wrapped.__name__, wrapped.__doc__ = handler.__name__, handler.__doc__
    return wrapped


def _casts(console):
    if console.casts is None:
        from topside import tda

        console.casts = tda.load_casts_csv(Path(console.options.data_dir) / "ctd_casts.csv")
    return console.casts


GENERIC_FIELDS = ("depth_m", "pressure_dbar", "c_mps", "temperature_c", "salinity_psu")
# Header names tried for a CSV given without declared columns: ours (ctd_casts.csv) and a few common spellings.
DEFAULT_COLUMNS = {"depth_m": ("depth_m", "depth", "Depth"), "pressure_dbar": ("pressure_dbar", "pressure", "Pressure"),
                   "c_mps": ("sound_speed_mps", "c_mps", "sound_speed", "SoundSpeed"),
                   "temperature_c": ("temperature_c", "temperature", "Temperature"),
                   "salinity_psu": ("salinity_psu", "salinity", "Salinity")}


def _csv_columns(path: Path, declared: list[str]) -> dict[str, str]:
    """Declared `field=COLUMN` words, else the header names of DEFAULT_COLUMNS found in the file's first line."""
    columns = {}
    for word in declared:
        name, sep, column = word.partition("=")
        if not sep or name not in GENERIC_FIELDS:
            raise UsageError(f"declare columns as FIELD=COLUMN with FIELD one of {', '.join(GENERIC_FIELDS)}; got {word!r}")
        columns[name] = column
    if columns:
        return columns
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            header = next((line for line in handle if line.strip() and not line.startswith("#")), "")
    except OSError as exc:
        raise ConsoleError(f"cannot read {path}: {exc.strerror}") from None
    names = [n.strip().strip('"') for n in header.replace(";", ",").replace("\t", ",").split(",")]
    for name, candidates in DEFAULT_COLUMNS.items():
        found = next((c for c in candidates if c in names), None)
        if found:
            columns[name] = found
    if "c_mps" in columns:
        columns.pop("temperature_c", None)
        columns.pop("salinity_psu", None)
    return columns


def _set_cast(console, cast, label: str):
    from topside import tda

    gridded = tda.preprocess(cast, console.eof_set.depth_m)
    console.cast, console.cast_label, console.gridded = cast, label, gridded
    console.ranking = None
    console.prepared = None
    console.prepared_transmitted = False
    return Result(render.cast_text(console), render.cast_record(console), state=True,
                  warnings=_training_warnings(console))


def _training_warnings(console) -> list[dict]:
    """The cast against the set's training, said as soon as the cast is loaded (before a ranking that takes a
    minute, or fails): a cast the set cannot represent is the operator's first question, not the last."""
    from topside import tda

    if console.gridded is None or console.gridded.fit_problem(console.eof_set.num_eofs):
        console.plausibility = None
        return []
    check = tda.training_check(console.gridded, console.eof_set, set_name=console.eof_set_name,
                               cast_label=console.cast_label)
    console.plausibility = check
    return [{"warning": check.text(), "kind": "outside_training", **check.to_json()}] if check.outside else []


@_tda_errors
def cmd_cast(console, words):
    from topside import tda

    if not words:
        if console.cast is None:
            raise NotReadyError("no cast loaded: `cast N` or `cast --file F`")
        return _result(render.cast_text(console), render.cast_record(console), state=True)
    if words[0] == "--file":
        if len(words) < 2:
            raise UsageError("usage: cast --file F.cnv | F.rsk | F.csv [FIELD=COLUMN ...]")
        path = Path(words[1]).expanduser()
        suffix = path.suffix.lower()
        if suffix in (".cnv", ".rsk"):  # both name their own channels; an .rsk is a database, not text
            if len(words) > 2:
                raise UsageError(f"a {suffix} file names its own columns: cast --file F{suffix}")
            cast = tda.load_cnv(path) if suffix == ".cnv" else tda.load_rsk(path)
        else:
            try:
                cast = tda.load_generic_csv(path, _csv_columns(path, words[2:]))
            except ValueError as exc:  # the declared columns are not enough (the TDA says which are missing)
                raise UsageError(f"{path}: {exc}; declare them, e.g. cast --file {path.name} depth_m=Depth c_mps=SV") from None
        return _set_cast(console, cast, path.name)
    if words[0] == "--time":
        if len(words) < 2:
            raise UsageError("usage: cast --time 2020-03-09T06:05")
        cast = tda.select_cast(_casts(console), time=" ".join(words[1:]))
    else:
        if len(words) != 1:
            raise UsageError("usage: cast N | cast --time T | cast --file F")
        cast = tda.select_cast(_casts(console), number=_int(words[0], "the cast number", 1))
    return _set_cast(console, cast, f"cast {cast.number}")


def cmd_mode(console, words):
    if not words:
        return _result(f"mode {console.mode}", {"mode": console.mode}, state=True)
    if len(words) != 1 or words[0] not in ("thesis", "full"):
        raise UsageError("usage: mode thesis|full")
    if words[0] != console.mode:
        console.mode = words[0]
        console.ranking = None
    return _result(f"mode {console.mode}", {"mode": console.mode}, state=True)


def _need_cast(console):
    if console.gridded is None:
        raise NotReadyError("no cast loaded: `cast N` (1-10) or `cast --file F` first")
    return console.gridded


@_tda_errors
def cmd_rank(console, words):
    from topside import tda

    shown = render.TEXT_ROWS
    if words == ["--all"]:
        shown = None
    elif len(words) == 2 and words[0] == "--top":
        shown = _int(words[1], "--top", 1)
    elif words:
        raise UsageError("usage: rank [--top N | --all]")
    gridded = _need_cast(console)
    started = time.perf_counter()

    def progress(done, total):
        console.ui.progress(done, total, "ray traces")

    ranking = tda.rank(gridded, console.eof_set, mode=console.mode, config=tda.RankConfig(), progress=progress)
    elapsed = time.perf_counter() - started
    training = tda.training_check(gridded, console.eof_set, set_name=console.eof_set_name, cast_label=console.cast_label)
    checks = _check_rows(console, ranking)
    console.ranking, console.plausibility = ranking, training
    console.ranking_label = f"{console.cast_label}, {console.mode} mode, {console.eof_set_name}"
    rows = [dict(row, **checks[row["rank"]].to_json()) for row in ranking.to_json_rows()]
    warnings = _ranking_warnings(training, checks)
    if shown == render.TEXT_ROWS:  # the default view fits 80 x 24: the warnings take the place of rows
        taken = sum(len(wrap(f"WARNING: {w['warning']}").splitlines()) for w in warnings)
        shown = max(3, shown - taken)
    return Result(render.ranking_table(console, rows, elapsed, shown), rows, rows=True, warnings=warnings)


def _check_rows(console, ranking) -> dict:
    """Every row's weights against the training KDE, the vehicle's bounds and the codec's (rank -> RowCheck),
    kept with the ranking they were made for: `choose` must refuse exactly what `rank` marked."""
    from topside import tda

    if console.checked_ranking is not ranking:
        bounds = tda.WeightBounds.for_set(ranking.eof_set, console.options.kde_margin,
                                          console.builder.weight_wire_bounds(), set_name=console.eof_set_name)
        console.row_checks = {row.rank: tda.check_row(row.weights, row.eofs, bounds) for row in ranking.rows}
        console.checked_ranking = ranking
    return console.row_checks


def _ranking_warnings(training, checks: dict) -> list[dict]:
    """The warnings `rank` prints under its table (and as JSON objects on stderr): the cast outside the set's
    training, with the figure; rows that cannot be sent; rows outside the training KDE that can."""
    warnings = []
    if training.outside:
        warnings.append({"warning": training.text(), "kind": "outside_training", **training.to_json()})
    total = len(checks)
    refused = [n for n, c in checks.items() if not c.sendable]
    atypical = [n for n, c in checks.items() if c.sendable and c.outside_kde]
    sendable = sorted(n for n, c in checks.items() if c.sendable)
    if refused:
        how_many = f"{len(refused)} of {total} rows" if sendable else f"none of the {total} rows"
        best = f"; the best sendable row is rank {sendable[0]}" if sendable else ""
        warnings.append({"warning": f"{how_many} can{'not' if sendable else ''} be sent (send NO: a weight outside what"
                                    f" the vehicle accepts or the codec carries); `choose` refuses them{best}",
                         "kind": "unsendable_rows", "rows": len(refused), "of": total,
                         "best_sendable_rank": sendable[0] if sendable else None})
    if atypical:
        warnings.append({"warning": f"{len(atypical)} of {total} rows have weights outside the training KDE (send kde):"
                                    " the vehicle accepts them within its kde_margin, but no training profile had them",
                         "kind": "outside_kde_rows", "rows": len(atypical), "of": total})
    return warnings


def _need_ranking(console):
    if console.ranking is None:
        raise NotReadyError("no ranking: `cast N` and `rank` first")
    return console.ranking


def _rank(console, text: str) -> int:
    return _int(text, "the rank", 1, len(_need_ranking(console).rows))


@_tda_errors
def cmd_sets(console, words):
    from topside import tda

    sets = console.load_eof_sets()
    if words:
        if len(words) != 1:
            raise UsageError("usage: sets [ID]")
        name, _ = console.find_set(words[0])
        if name != console.eof_set_name:
            console.eof_set_name = name
            console.ranking = None
            console.prepared = None
            console.prepared_transmitted = False
            if console.cast is not None:
                console.gridded = tda.preprocess(console.cast, console.eof_set.depth_m)
        return Result(f"ranking with EOF set {name} (0x{console.eof_set.set_id:08x})",
                      {"set": name, "eof_set_id": console.eof_set.set_id}, state=True,
                      warnings=_training_warnings(console))
    _need_cast(console)
    choices = tda.choose_set(console.gridded, list(sets.values()))
    records = []
    for name, choice in zip(sets, choices):
        record = render.jsonable(choice)
        record.pop("mae_mps", None)  # every subset's error: the figure's data, not the table's
        record["file"] = name
        records.append(record)
    text = f"EOF sets for {console.cast_label}:\n{tda.choose_set_text(choices)}\n`sets ID` ranks with another set"
    return _result(text, records, rows=True)


@_tda_errors
def cmd_show(console, words):
    """`show N` is the numbers, `show N sketch` the picture: each page fits 80 x 24 with the prompt and toolbar
    (the whole was 39 lines and scrolled its start away). --json carries everything either way."""
    from topside import tda

    if len(words) not in (1, 2) or (len(words) == 2 and words[1] not in tda.SHOW_PAGES):
        raise UsageError(f"usage: show N [{'|'.join(tda.SHOW_PAGES)}]")
    n = _rank(console, words[0])
    page = words[1] if len(words) == 2 else "weights"
    ranking = console.ranking
    row = ranking.row(n)
    check = _check_rows(console, ranking)[n]
    record = render.jsonable(row.to_json())
    record["percentiles"] = render.jsonable(tda.weight_percentiles(ranking.eof_set, row.weights, row.eofs))
    record["ranging_error"] = render.jsonable(tda.nominal_ranging_error(ranking, n))
    record.update(check.to_json())
    text = tda.show_text(ranking, n, width=79, page=page)
    if page == "weights":
        text += "\n" + render.send_verdict(check) + f"\n`show {n} sketch`: cast vs estimate; `choose {n}` prepares it"
    return _result(text, record)


@_tda_errors
def cmd_plot(console, words):
    from topside import tda

    if len(words) > 1:
        raise UsageError("usage: plot [N]")
    n = _rank(console, words[0]) if words else 1
    _need_ranking(console)
    out_dir = Path(console.options.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [Path(p) for p in tda.plot_tda(console.ranking, n, out_dir)]
    console.last_plot = paths
    text = f"{len(paths)} figures (rank {n} highlighted):\n" + "\n".join(f"  {p}" for p in paths)
    return _result(text, {"rank": n, "figures": [str(p) for p in paths]})


# --- preparing messages ------------------------------------------------------------------------------------------------

def cmd_choose(console, words):
    if len(words) != 1:
        raise UsageError("usage: choose N")
    n = _rank(console, words[0])
    row = console.ranking.row(n)
    weights = [float(w) for w in row.weights]
    eof_set = console.eof_set
    if len(weights) != eof_set.num_eofs:
        raise ConsoleError(f"rank {n} has {len(weights)} weights but set {console.eof_set_name} has {eof_set.num_eofs} EOFs")
    check = _check_rows(console, console.ranking)[n]
    first = check.first_refusal()
    if first is not None:
        sendable = sorted(r for r, c in console.row_checks.items() if c.sendable)
        instead = (f"rank {sendable[0]} is the best sendable row" if sendable else
                   "no row of this ranking can be sent (`sets` compares the loaded EOF sets; `base-offset` is the"
                   " backdoor when none fits)")
        raise UnsendableRow(f"rank {n} cannot be sent: {check.refusal()}. Nothing prepared; {instead}", n, first.eof,
                            first.weight_mps, first.bound, first.low_mps, first.high_mps)
    summary = f"rank {n} of {console.ranking_label}"
    console.prepared = console.builder.prepare_update(eof_set.set_id, weights, summary)
    console.prepared_transmitted = False
    warnings = []
    if check.outside_kde:
        listed = ", ".join(map(str, check.outside_kde))
        warnings.append({"warning": f"EOF{'s' if len(check.outside_kde) > 1 else ''} {listed} of rank {n} lie outside"
                                    " the training KDE: the vehicle accepts them within its kde_margin, but no training"
                                    " profile had such weights", "kind": "outside_kde", "rank": n,
                         "eofs": list(check.outside_kde)})
    if console.plausibility is not None and console.plausibility.outside:
        warnings.append({"warning": console.plausibility.text(), "kind": "outside_training",
                         **console.plausibility.to_json()})
    return Result(render.prepared_text(console, console.prepared, weights), console.prepared.describe(),
                  warnings=warnings)


def cmd_select_set(console, words):
    if len(words) != 1:
        raise UsageError("usage: select-set ID")
    name, eof_set = console.find_set(words[0])
    console.prepared = console.builder.prepare_select(eof_set.set_id, f"switch to set {name}")
    console.prepared_transmitted = False
    return _result(render.prepared_text(console, console.prepared), console.prepared.describe())


def cmd_base_offset(console, words):
    eof_set = console.eof_set
    offsets: dict[int, float] = {}
    for word in words:
        level_text, sep, value_text = word.partition("=")
        if not sep:
            raise UsageError(f"usage: base-offset LEVEL=OFFSET ...; {word!r} has no '='")
        level = _int(level_text, "LEVEL", 0, eof_set.num_depth - 1)
        try:
            offsets[level] = float(value_text)
        except ValueError:
            raise UsageError(f"OFFSET must be a number in m/s, got {value_text!r}") from None
    described = ", ".join(f"{eof_set.depth_m[k]:g} m {v:+.2f}" for k, v in sorted(offsets.items())) or "restore baseval"
    summary = f"base offset of set {console.eof_set_name}: {described}"
    console.prepared = console.builder.prepare_base_offset(eof_set.set_id, offsets, summary)
    console.prepared_transmitted = False
    return _result(render.prepared_text(console, console.prepared), console.prepared.describe())


# --- sending -----------------------------------------------------------------------------------------------------------

def _need_link(console):
    if console.link is None:
        raise NotReadyError("no topside modem: `port DEVICE` attaches one (or start with --port DEVICE)")
    return console.link


REJECTION_HINTS = {
    "STALE_SEQUENCE": "the vehicle applied a later sequence; its next VehicleStatus moves the console past it",
    "BAD_AUTHENTICATION": "the console's --key is not the vehicle's",
    "UNKNOWN_SET": "the vehicle has no such EOF set loaded (`status` shows the one it runs)",
    "OUT_OF_BOUNDS": "a weight or offset lies outside what the vehicle accepts for that set",
}


def _never_heard(link, vehicle: int) -> str | None:
    """The warning for a vehicle this port has never decoded a message from: a send into silence is most often
    a wrong --vehicle, a vehicle out of range or asleep, and then the Ack wait only tells so a minute later."""
    if link.heard_from(vehicle) is not None:
        return None
    return (f"vehicle {vehicle} has never been heard on {link.url} (no VehicleStatus or Ack decoded since the port"
            f" opened): it may be out of range or asleep, or not modem {vehicle} (--vehicle)")


def _confirmed(console, prepared: Prepared, vehicle: int, sequence: int, warning: str | None = None) -> bool:
    question = (f"{prepared.name} ({prepared.summary}): {prepared.size_bytes} bytes, rate {RATE},"
                f" {'signed' if prepared.authenticated else 'UNSIGNED'}.\nSend it to vehicle {vehicle} as sequence {sequence}"
                f"{' although it was never heard' if warning else ''}?")
    if console.ui.confirm(question, warning=warning):
        return True
    if not console.ui.interactive:
        raise ConsoleError("not sent: script mode sends only with --yes")
    return False


def _await_ack(console, link, prepared: Prepared, vehicle: int, sequence: int, since: int):
    timeout = console.options.ack_timeout_s
    message_id = console.builder.plain.schema(prepared.name).id
    try:
        ack = link.wait_ack(vehicle, message_id, sequence, since, timeout,
                            authenticated_only=console.builder.key is not None)
    except KeyboardInterrupt:
        raise AckTimeout(f"stopped waiting for the Ack of {prepared.name} sequence {sequence}; it was sent once and"
                         " not resent (`send` sends it again as a new sequence, after asking)", sequence) from None
    if ack is None:
        unverified = link.counters["unverified Acks ignored"]
        forged = f" ({unverified} Ack(s) without a valid tag were ignored)" if unverified else ""
        raise AckTimeout(f"no Ack from vehicle {vehicle} for {prepared.name} sequence {sequence} within {timeout:g} s{forged}."
                         " It was transmitted once and NOT resent; `send` transmits it again as a new sequence"
                         " (after asking).", sequence)
    return ack


def cmd_send(console, words):
    _no_args(words, "send")
    prepared: Prepared | None = console.prepared
    if prepared is None:
        raise NotReadyError("nothing to send: `choose N`, `select-set ID` or `base-offset ...` first")
    link = _need_link(console)
    vehicle = console.options.vehicle_id
    status = link.status_of(vehicle)
    if status is not None:  # a lost or older state file: move ahead of what the vehicle applied
        console.sequences.observe_vehicle(status.values["last_sequence"])
    if not _confirmed(console, prepared, vehicle, console.sequences.next_sequence, _never_heard(link, vehicle)):
        return _result("not sent", {"sent": False, "message": prepared.name})
    sequence = console.sequences.allocate()  # persisted before the frame exists: a number is never reused
    frame = console.builder.finalize(prepared, sequence, link.now_s())  # the modem's clock, as the vehicle's
    since = link.mark()
    try:
        attempts = link.transmit(vehicle, frame, retries=console.options.retries)
    except LinkError as exc:  # it may have gone on the air all the same: then `quit` must not call it unsent
        console.prepared_transmitted = console.prepared_transmitted or exc.maybe_sent
        raise
    console.prepared_transmitted = True
    console.ui.notice(f"sent as sequence {sequence} (attempt {attempts}); waiting up to"
                      f" {console.options.ack_timeout_s:g} s for the Ack (Ctrl-C stops waiting)")
    ack = _await_ack(console, link, prepared, vehicle, sequence, since)
    result = ack.values["result"]
    trust = "" if ack.authenticated or console.builder.key is not None else " (no key: the Ack is unverified)"
    if result != "ACCEPTED":
        hint = f"; {REJECTION_HINTS[result]}" if result in REJECTION_HINTS else ""
        raise Rejected(f"vehicle {vehicle} rejected {prepared.name} sequence {sequence}: {result}{trust}{hint}",
                       result, sequence)
    record = {"sent": True, "message": prepared.name, "sequence": sequence, "attempts": attempts, "result": result,
              "authenticated_ack": ack.authenticated, "bytes": len(frame)}
    console.last_accepted = record
    console.prepared = None
    return _result(f"accepted: vehicle {vehicle} applied {prepared.name} sequence {sequence}{trust}", record)


def cmd_status(console, words):
    _no_args(words, "status")
    link = _need_link(console)
    status = link.status_of(console.options.vehicle_id)
    if status is None:
        return _result(f"no VehicleStatus heard from vehicle {console.options.vehicle_id} yet", {"status": None})
    record = dict(status.values, src=status.src, age_s=round(time.monotonic() - status.wall_s, 1),
                  authenticated=status.authenticated)
    return _result(render.status_text(record), record)


def cmd_link(console, words):
    _no_args(words, "link")
    if console.link is None:
        return _result("no port (start with --port DEVICE)", {"port": None, "state": "none"})
    record = console.link.describe()
    record["next_sequence"] = console.sequences.next_sequence
    return _result(render.link_text(record), record)


def cmd_port(console, words):
    """Attach the topside modem without leaving the console: an operator who plugs the modem in after an hour of
    casts and rankings must not have to quit and lose them."""
    if len(words) != 1:
        raise UsageError("usage: port DEVICE (a serial device such as /dev/ttyUSB0, or a pyserial URL)")
    previous = console.link.url if console.link is not None else None
    try:
        console.attach(words[0])
    except ConsoleError as exc:
        still = f"; still attached to {console.link.url}" if console.link is not None else ""
        raise LinkError(f"port {words[0]} not attached: {exc}{still}") from None
    record = console.link.describe()
    record["next_sequence"] = console.sequences.next_sequence
    record["replaced"] = previous
    kept = "; the cast, the ranking and any prepared message are kept" if console.cast is not None else ""
    return _result(render.link_text(record) + kept, record)


def cmd_quit(console, words):
    """Leave; but a prepared message that never went on the air is work the operator may have forgotten: ask
    first (in a script, refuse unless --yes, and say why)."""
    _no_args(words, "quit")
    prepared = console.prepared
    if prepared is not None and not console.prepared_transmitted:
        question = f"{prepared.name} ({prepared.summary}) is prepared and was never sent.\nQuit and drop it?"
        if not console.ui.confirm(question):
            if not console.ui.interactive:
                raise ConsoleError(f"not quitting: {prepared.name} ({prepared.summary}) is prepared and was never"
                                   " sent; a script drops it only with --yes (or `send` it first)")
            return _result(f"not quitting: `send` transmits {prepared.name}; `quit` again asks again",
                           {"quit": False, "prepared": prepared.name})
    raise Quit()

