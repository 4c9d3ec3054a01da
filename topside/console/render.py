"""Text for people (fits 80 columns) and plain JSON records, for the handlers' results."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .messages import BITS_PER_S, FRAME_BYTES, FRAMES, RATE


@dataclass
class Result:
    """What a command produced: `text` for people, `data` for --json (a dict, or a list of row dicts)."""

    text: str = ""
    data: object = None
    rows: bool = False   # data is a table: one JSON object per line
    state: bool = False  # the command only changed state: in --json mode its record goes to stderr, not stdout
    warnings: list = dataclasses.field(default_factory=list)  # {"warning": text, ...figures}: shown after the text


TEXT_ROWS = 15  # rows of the ranking shown as text (the table then fits 80 x 24); --json prints them all


def wrap(text: str, width: int = 79) -> str:
    """Long lines folded at spaces, continuation indented: errors and notices stay readable at 80 columns. A word
    is never split (nor at its hyphens), so a file path or a device name can still be copied from the screen."""
    import textwrap

    return "\n".join(textwrap.fill(line, width, subsequent_indent="  ", break_on_hyphens=False,
                                    break_long_words=False) if len(line) > width else line
                     for line in text.splitlines())


def jsonable(value):
    """Numbers, lists and dicts only (numpy and dataclasses converted), for json.dumps."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {k: jsonable(v) for k, v in dataclasses.asdict(value).items()}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "isoformat"):
        return value.isoformat()
    return value


def cast_record(console) -> dict:
    """The cast's JSON record: the GriddedCast's own record (provenance, position, warnings, notes, filled-in
    depths) plus what only the console knows (its label, the EOF set, whether the cast can be fitted).

    A script reading `cast --json` must be able to tell measured from filled-in depths and see what the reader
    removed, exactly as a person reading the text can.
    """
    cast, gridded = console.cast, console.gridded
    return jsonable({**gridded.to_json(), "cast": console.cast_label, "number": cast.number, "id": cast.id,
                     "max_depth_m": float(cast.max_depth_m), "levels": int(console.eof_set.num_depth),
                     "eof_set": console.eof_set_name, "fit_problem": gridded.fit_problem(console.eof_set.num_eofs)})


def cast_summary(console) -> str:
    r = cast_record(console)
    when = f", {console.cast.time_label()}" if console.cast.time is not None else ""
    return (f"{r['cast']} ({r['source']}{when}): {r['samples']} samples to {r['max_depth_m']:.0f} m\n"
            f"  1 m bins to {r['deepest_bin_m']:.0f} m; {r['covered_levels']} of {r['levels']} levels of"
            f" {r['eof_set']} covered")


def filled_line(record: dict) -> str | None:
    """'  FILLED IN, NOT MEASURED: 0-160, 179 m (EOF levels 0, 10, ... m)', or None when every bin was measured.

    It is the first line after the summary: a profile whose top 160 m were invented must not look measured.
    """
    if not record["filled_depths_m"]:
        return None
    levels = record["filled_levels_m"]
    at_levels = f" (EOF levels {', '.join(f'{z:g}' for z in levels)} m)" if levels else " (no EOF level)"
    return f"  FILLED IN, NOT MEASURED: {record['filled_depths_m']} m{at_levels}"


def cast_text(console) -> str:
    """The summary, the filled-in depths, why the cast cannot be fitted (if so), then every note."""
    record = cast_record(console)
    lines = [cast_summary(console), filled_line(record)]
    if record["fit_problem"]:
        lines.append(f"  cannot be fitted: {record['fit_problem']}")
    lines += [f"  note: {note}" for note in record["notes"]]
    return wrap("\n".join(line for line in lines if line))


def _eofs(row) -> str:
    return ",".join(str(k) for k in row["eofs"])


def ranking_table(console, rows: list[dict], elapsed_s: float, shown: int | None = TEXT_ROWS) -> str:
    """The ranking as text. The `send` column says whether `choose` will take the row: ok, kde (sendable, but a
    weight lies outside the training KDE) or NO (outside what the vehicle accepts or the codec carries)."""
    lines = [f"{console.ranking_label}: {len(rows)} subsets ranked in {elapsed_s:.2f} s",
             "rank  EOFs            combo  env m/s  ray err m  spread m   penalty  send"]
    shown = len(rows) if shown is None else shown
    for row in rows[:shown]:
        lines.append(f"{row['rank']:>4}  {_eofs(row):<14}  {row['combo']:>5}  {row['env_mae_mps']:>7.3f}"
                     f"  {row['ray_error_m']:>9.2f}  {row['ray_spread_m']:>8.2f}  {row['penalty']:>8.3f}"
                     f"  {row.get('send', ''):>4}")
    if len(rows) > shown:
        lines.append(f"({len(rows) - shown} more: `rank --all` or --json; `show N` for one)")
    return "\n".join(lines)


def send_verdict(check) -> str:
    """One line for `show N`: whether the row can be sent, and if not the first EOF and the bound it breaks."""
    first = check.first_refusal()
    if first is not None:
        whose = "the codec's" if first.bound == "wire" else "the vehicle's"
        return (f"send: NO (EOF {first.eof}: {first.weight_mps:.3f} m/s, outside {whose}"
                f" {first.low_mps:.3f}..{first.high_mps:.3f})")
    if check.outside_kde:
        return f"send: ok, but EOF {', '.join(map(str, check.outside_kde))} outside the training KDE"
    return "send: ok (every weight inside its training KDE)"


def prepared_text(console, prepared, fitted=None) -> str:
    lines = [f"{prepared.name}: {prepared.summary}", f"  EOF set 0x{prepared.values['eof_set_id']:08x}"]
    if prepared.name == "EnvironmentUpdate":
        lines.append("  EOF     fitted m/s    sent m/s  (0.001 m/s steps)")
        for item in prepared.quantised["weights"]:
            k = item["index"]
            fit = f"{fitted[k - 1]:>12.4f}" if fitted is not None else " " * 12
            lines.append(f"  {k:>3}   {fit}  {item['weight']:>10.3f}")
    elif prepared.name == "EnvironmentBaseOffset":
        eof_set = console.eof_set
        if not prepared.quantised["offsets"]:
            lines.append("  no offsets: the vehicle restores the file's baseval")
        for item in prepared.quantised["offsets"]:
            lines.append(f"  level {item['level']:>2} ({eof_set.depth_m[item['level']]:g} m): {item['offset']:+.2f} m/s")
    tag = " incl. the 4-byte tag" if prepared.authenticated else " (no key: UNSIGNED)"
    lines.append(f"  {prepared.size_bytes} of {FRAME_BYTES} bytes{tag}")
    lines.append(f"  rate {RATE} (FSK {BITS_PER_S:g} bit/s), {FRAMES} frame, ~{prepared.airtime_s:.1f} s on the air")
    lines.append(f"  `send` transmits it after asking (next sequence {console.sequences.next_sequence})")
    return "\n".join(lines)


def status_text(r: dict) -> str:
    flags = [name for name in ("modem_ok", "navigation_ok", "environment_loaded", "clock_synced") if not r.get(name)]
    alarms = [name for name in ("low_battery", "leak", "fault") if r.get(name)]
    lines = [f"vehicle (modem {r['src']}), heard {r['age_s']:.0f} s ago"
             + ("" if r["authenticated"] else " (no valid tag)"),
             f"  position x {r['x']:.1f} m, y {r['y']:.1f} m, depth {r['depth']:.1f} m,"
             f" +- {r['position_uncertainty']:.1f} m (1 sigma)",
             f"  EOF set 0x{r['eof_set_id']:08x}, weights hash 0x{r['weights_hash']:04x}, last sequence {r['last_sequence']}"]
    if flags:
        lines.append("  not ok: " + ", ".join(flags))
    if alarms:
        lines.append("  ALARM: " + ", ".join(alarms))
    return "\n".join(lines)


def link_text(r: dict) -> str:
    counters = ", ".join(f"{k} {v}" for k, v in sorted(r["counters"].items())) or "no traffic"
    lines = [f"port {r['port']}: {r['state']}, modem id {r['modem_id']}", f"  {counters}",
             f"  next outgoing sequence {r['next_sequence']}"]
    if r["last_error"]:
        lines.append(f"  last error: {r['last_error']}")
    return "\n".join(lines)


def toolbar(console) -> str:
    """One line (<= 79 columns) for the bottom toolbar: link state and the vehicle's last status."""
    link = console.link
    if link is None:
        left = "link: none"
    else:
        left = f"link: {link.state[:24]}"
    status = link.status_of(console.options.vehicle_id) if link is not None else None
    if status is None:
        right = "vehicle: not heard"
    else:
        import time

        v = status.values
        age = time.monotonic() - status.wall_s
        right = (f"veh ({v['x']:.0f},{v['y']:.0f}) +-{v['position_uncertainty']:.0f} m"
                 f" set {v['eof_set_id']:08x} seq {v['last_sequence']} {age:.0f}s ago")
    text = f" {left} | {right} | {console.mode}"
    return text[:79]
