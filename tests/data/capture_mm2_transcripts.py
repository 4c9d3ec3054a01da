"""Regenerate the Micro-Modem transcripts under tests/data from hwsim (run by hand, not by pytest):

    .venv/bin/python tests/data/capture_mm2_transcripts.py

hwsim runs tests/scenarios/daemon.toml; a `ModemSession` sits on the vehicle's pty and another on the camp's, each
behind a real `SerialLink` (pyserial on the pty). The vehicle sends an `Ack` message to the camp with an
acknowledgement request; then the camp sends an authenticated `EnvironmentUpdate` to the vehicle; the vehicle hears
the north beacon's `BeaconPing`s. Every line in and out is written as `t_s dir line`, `t_s` in seconds after the
session connected, `<` from the modem, `>` to the modem. The first line holds the session config as JSON.
"""

import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parents[1]))

from hil import running  # noqa: E402

from codec.bits import Authenticator, Codec  # noqa: E402
from codec.messages import load_project_messages  # noqa: E402
from onboard.modem import Priority, RawLine, Ready, Reception, SendDone, SerialLink, ModemSession, SessionConfig  # noqa: E402

KEY = b"virtual-ocean-test-key-0123456789"  # the key the tests verify the EnvironmentUpdate with
SPEED = 5.0


class Recorder:
    def __init__(self, name: str, config: dict):
        self.name, self.config = name, config
        self.session = ModemSession(SessionConfig.from_dict(config), emit_lines=True)
        self.rows: list[str] = []
        self.t0: float | None = None
        self.events: list = []

    def take(self, events) -> list:
        for event in events:
            if isinstance(event, RawLine):
                now = time.monotonic()
                self.t0 = now if self.t0 is None else self.t0
                self.rows.append(f"{now - self.t0:.4f} {'<' if event.direction == 'in' else '>'} {event.line}")
            else:
                self.events.append(event)
        return events

    def write(self, path: Path, note: str) -> None:
        header = [f"# {note}", f"# config: {json.dumps(self.config)}", "# t_s dir line  ('<' from the modem, '>' to the modem)"]
        path.write_text("\n".join(header + self.rows) + "\n")


def main() -> None:
    signer = Codec(load_project_messages(), Authenticator(KEY))
    plain = Codec(load_project_messages())
    with running("daemon.toml", speed=SPEED) as sim:
        ports = sim.port_map()
        vehicle = Recorder("vehicle", {"modem_id": 1, "keepalive_s": 1.0})
        camp = Recorder("camp", {"modem_id": 16, "keepalive_s": 30.0})
        links = {r.name: SerialLink(ports[r.name]["link"], 19200, r.session) for r in (vehicle, camp)}
        end = time.monotonic() + 8.0
        state = "start"
        while time.monotonic() < end:
            for recorder in (vehicle, camp):
                for event in recorder.take(links[recorder.name].poll(0.02)):
                    utc = sim.now()
                    if recorder is vehicle and isinstance(event, Ready) and state == "start":
                        frame = plain.encode("Ack", {"acked_id": 100, "acked_sequence": 7, "result": "ACCEPTED", "time": utc})
                        links["vehicle"].send(16, [frame], rate=1, ack=True, priority=Priority.ACK)
                        state = "ack sent"
                    elif recorder is vehicle and isinstance(event, SendDone) and state == "ack sent":
                        update = signer.encode("EnvironmentUpdate", {"eof_set_id": 12345, "sequence": 8, "time": utc,
                                                                     "weights": [{"index": 1, "weight": -6.112}]})
                        links["camp"].send(1, [update], rate=0, ack=True, priority=Priority.ENVIRONMENT)
                        state = "update sent"
            beacons = [e for e in vehicle.events if isinstance(e, Reception) and e.src == 11]
            if state == "update sent" and len(beacons) >= 2 and camp.session.tx.name == "IDLE":
                break
        for link in links.values():
            link.close()
    note = f"captured from hwsim tests/scenarios/daemon.toml at speed {SPEED:g} by tests/data/capture_mm2_transcripts.py"
    vehicle.write(HERE / "mm2_vehicle.transcript", note + "; vehicle (id 1) pty")
    camp.write(HERE / "mm2_camp.transcript", note + "; camp (id 16) pty")
    for recorder in (vehicle, camp):
        print(recorder.name, len(recorder.rows), "lines;", [type(e).__name__ for e in recorder.events])


if __name__ == "__main__":
    main()
