"""The channel fails honestly: collisions by SNR, half duplex, fading and noise, and the failures the firmware reports
($CAMSG BAD_CRC and PACKET_TIMEOUT, $CACST modes) match the truth file; --perfect-channel hears everything."""

import collections
import time
from pathlib import Path

from hil import Client, running
from hwsim.truth import read_truth

ICEX20 = Path(__file__).resolve().parents[1] / "firmware_configs" / "scenarios" / "icex20.toml"


def _receptions(truth_path, rx: str) -> list[dict]:
    return [r for r in read_truth(truth_path) if r["type"] == "reception" and r["rx_node"] == rx]


def test_a_collision_between_two_beacons_gives_the_documented_failure_at_the_receiver(tmp_path):
    truth_path = tmp_path / "truth.jsonl"
    with running("collision.toml", speed=20.0, start=False, truth_path=truth_path) as sim:
        listener = Client(sim, "listener")
        sim.start(duration_s=40.0)  # one beacon cycle (the first slots pass while the beacons set up)
        while sim.running():
            listener.poll()
        time.sleep(0.2)
        listener.poll()
    received = [line_.split("*")[0] for line_ in listener.lines if line_.startswith(("$CARXP", "$CACYC", "$CARXD", "$CAMSG", "$CACST"))]
    # The far beacon's cycle init is the packet the receiver locks on; the near one's, 15 dB stronger, lands on it:
    # the cycle init fails its CRC, no data is listened for, and the near beacon is not even detected.
    assert [r.split(",")[0] for r in received] == ["$CARXP", "$CAMSG", "$CACST"]
    assert received[1] == "$CAMSG,BAD_CRC,2"
    (cst,) = listener.typed("$CACST")
    assert (cst.mode, cst.packet_type, cst.src) == (1, 2, 21) and cst.snr_out < 0 < cst.snr_in
    fates = {(r["tx_node"], r["kind"]): (r["fate"], r["reason"]) for r in _receptions(truth_path, "listener")}
    assert fates == {("far", "cycle_init"): ("collided", "interference"), ("near", "cycle_init"): ("collided", "receiver_busy"),
                     ("far", "data"): ("missed", "no_cycle_init"), ("near", "data"): ("missed", "no_cycle_init")}


def test_half_duplex_a_transmitting_modem_hears_nothing(tmp_path):
    truth_path = tmp_path / "truth.jsonl"
    with running("pair.toml", speed=4.0, perfect_channel=True, truth_path=truth_path) as sim:
        alpha, bravo = Client(sim, "alpha"), Client(sim, "bravo")
        bravo.send("$CCCYC,0,2,1,1,0,3")  # three 64-byte PSK frames: 3.4 s on the air
        for frame in (1, 2, 3):
            bravo.wait_for("$CADRQ", count=frame)
            bravo.send("$CCTXD,2,1,0," + "ab" * 64)
        bravo.wait_for("$CATXP")
        # alpha starts a cycle at once: its cycle init (a short mini-packet) reaches bravo while bravo transmits. Its
        # data waits for the $CADRQ, so alpha is off the air when bravo's packet reaches it 1.5 s later (queued before,
        # its data packet would already be on the air then, and alpha would not even hear the packet start).
        alpha.send("$CCCYC,0,1,2,0,0,1")
        alpha.wait_for("$CADRQ")
        alpha.wait_for("$CARXP,1", timeout_s=15)  # bravo's long packet is arriving ...
        alpha.send("$CCTXD,1,2,0,c0ffee")  # ... and alpha's data goes on the air over it
        alpha.wait_for("$CAXST", count=2)  # the cycle init's and the data's
        time.sleep(2.0)
        alpha.poll()
        bravo.poll()
    # bravo was on the air when alpha's cycle init arrived (alpha's data comes as bravo stops: heard or not, by timing)
    assert not [line_ for line_ in bravo.lines if line_.startswith("$CACYC,0,1,2")]
    at_bravo = {r["kind"]: (r["fate"], r["reason"]) for r in _receptions(truth_path, "bravo")}
    assert at_bravo["cycle_init"] == ("half_duplex", "transmitting")
    at_alpha = {r["kind"]: (r["fate"], r["reason"]) for r in _receptions(truth_path, "alpha")}
    assert at_alpha["data"] == ("half_duplex", "transmitted_during_reception")
    # The host saw the packet start and nothing more: no cycle, no data, no statistics.
    assert not [line_ for line_ in alpha.lines if line_.startswith(("$CACYC,0,2,1", "$CARXD", "$CACST"))]


def test_the_calibrated_channel_fails_and_every_failure_is_reported_as_the_truth_file_says(tmp_path):
    truth_path = tmp_path / "truth.jsonl"
    listeners = ("vehicle", "camp", "west")
    with running(ICEX20, speed=100.0, start=False, truth_path=truth_path, seed=3) as sim:
        clients = {name: Client(sim, name) for name in listeners}
        sim.start(duration_s=600.0)
        while sim.running():
            for client in clients.values():
                client.poll()
        time.sleep(0.2)
        for client in clients.values():
            client.poll()
    records = read_truth(truth_path)
    fates = collections.Counter(r["fate"] for r in records if r["type"] == "reception")
    assert fates["detected"] > 100 and fates["missed"] > 50 and fates["crc_failure"] > 0  # the channel is not perfect
    for name, client in clients.items():
        received = [r for r in records if r["type"] == "reception" and r["rx_node"] == name and r["tx_node"] != "vehicle"]
        by_tx = {r["tx_id"]: r for r in received if r["kind"] == "cycle_init"}
        data = [r for r in received if r["kind"] == "data"]
        inits_ok = {tx_id for tx_id, r in by_tx.items() if r["fate"] == "detected"}
        # A data packet follows its cycle init: tx ids are consecutive.
        timeouts = [r for r in data if r["tx_id"] - 1 in inits_ok and r["frames"] == 0]
        lines = client.lines
        count = lambda prefix: sum(line_.startswith(prefix) for line_ in lines)  # noqa: E731
        assert count("$CAMSG,BAD_CRC,2") == sum(r["fate"] == "crc_failure" for r in by_tx.values()), name
        assert count("$CAMSG,BAD_CRC,1") == sum(r["fate"] == "crc_failure" for r in data), name
        assert count("$CAMSG,PACKET_TIMEOUT,1") == len(timeouts), name
        assert count("$CARXD") == sum(r["fate"] == "detected" for r in data), name
        modes = collections.Counter(c.mode for c in client.typed("$CACST"))
        assert modes[2] == len(timeouts) and modes[0] == len(inits_ok) + count("$CARXD"), name


def test_the_perfect_channel_hears_every_beacon_the_geometry_allows(tmp_path):
    truth_path = tmp_path / "truth.jsonl"
    with running(ICEX20, speed=100.0, start=False, truth_path=truth_path, perfect_channel=True) as sim:
        sim.start(duration_s=300.0)
        while sim.running():
            time.sleep(0.05)
    at_vehicle = collections.Counter((r["kind"], r["fate"]) for r in _receptions(truth_path, "vehicle"))
    assert at_vehicle[("data", "detected")] >= 5 * 9 and set(at_vehicle) == {("cycle_init", "detected"), ("data", "detected")}
