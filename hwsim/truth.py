"""hwsim's ground truth: a JSON-lines file that tests and the demo score against, written as the simulation runs.

One JSON object per line, flushed as it is written (a reader may follow the file live), each with a `type`:

- `header` (first line): `format` = "vo-hwsim-truth", `version` = 1, `scenario`, `scenario_path`, `mode` ("channel"
  or "replay"), `perfect_channel`, `seed`, `speed`, `start_utc`, `start_s`, `track_interval_s`, `channel` (the
  scenario's channel parameters), `nodes`: [{`name`, `modem_id`, `role`, `tx_depth_m`, `rx_depth_m`, `fixed`, `x_m`,
  `y_m` (fixed nodes), `slot`, `transponder_channel`, `dead_reckoning` (the velocity sensor's error model, for a node
  whose velocity goes to a socket: `--dead-reckoning`)}], `truth_ocean` (what the truth ocean is: the twin's
  description, `kind` = "twin", hwsim/twin.py, or the frozen profile, `kind` = "ctd_cast" | "vo_file" | "profile_csv").
- `track`: `t_s`, `node`, `x_m`, `y_m`: where a moving node truly is, every `track_interval_s` of simulation time.
  Fixed nodes have their position in the header only. Replay mode writes no tracks (its geometry is per reception).
- `transmission`: `id`, `t_s` (true time the packet left), `node`, `modem_id`, `kind` (cycle_init, data, ack,
  ping, ping_reply, mini, mini_reply, pdt, pdt_reply; a poll is a cycle_init whose `src` is not the sender), `rate`, `src`, `dest`, `num_bytes`, `frames`,
  `duration_s`, `x_m`, `y_m`, `depth_m`.
- `reception`: one per transmission per other node, written when its fate is settled: `tx_id`, `tx_node`,
  `rx_node`, `kind`, `fate` (detected, crc_failure, missed, collided, half_duplex), `reason` (why; null for
  detected), `t_s` (when settled), `range_m` (horizontal, transmitter at `t_s` of the transmission to receiver at the
  first arrival), `slant_range_m`, `travel_time_s` (true delay of the arrival the modem timed; of the first eigenray
  if none was timed; null with no eigenray), `first_arrival_s` (true delay of the first eigenray), `toa_error_s` (the
  modem's timing error added to the true arrival), `rx_x_m`, `rx_y_m`, `rx_depth_m`, `tx_x_m`, `tx_y_m`,
  `tx_depth_m`, `snr_db` (multipath against noise), `sinr_db` (what the demodulator had), `noise_db`, `level_db`
  (received level, dB re 1 uPa^2), `doppler_mps` (radial speed, positive closing), `frames`, `bad_frames`.
- `event`: `t_s`, `node`, `what` (boot, reboot, sleep, wake, reopen_pty, stall, unstall, lose_pps), `detail`.
- `end` (last line, on a clean stop): `t_s`, `transmissions`, `receptions`.

Times are POSIX seconds (UTC) of simulation time; positions are metres east (x) and north (y) in the scenario's
frame; depths are metres, positive down.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

FORMAT, VERSION = "vo-hwsim-truth", 1


def _clean(value):
    """JSON has no NaN or infinity; numpy scalars become Python numbers."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "item"):
        return _clean(value.item())
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


class TruthWriter:
    """Appends truth records to a file, one JSON object per line, flushed each time."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", encoding="utf-8")
        self.records = 0

    @property
    def closed(self) -> bool:
        return self._file.closed

    def write(self, record_type: str, /, **fields) -> None:
        if self._file.closed:
            return
        self._file.write(json.dumps({"type": record_type, **_clean(fields)}, separators=(",", ":")) + "\n")
        self._file.flush()
        self.records += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def read_truth(path: str | Path) -> list[dict]:
    """All records of a truth file (a torn last line, from a writer that is still running, is skipped)."""
    records = []
    with open(path, encoding="utf-8") as handle:
        for line in handle:
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return records


__all__ = ["TruthWriter", "read_truth", "FORMAT", "VERSION"]
