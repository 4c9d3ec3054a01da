"""Calibration of the channel against the ICEX20 field record: per-link reception rates, and the excess loss that
makes each link of the scenario receive at the field's rate.

Field rates (`field_link_rates`), from modem_events.csv, which holds only receptions, and the transmission schedule
of the field, which is inferred from them:
1. Each reception's transmit time is its reception time minus its OWTT, snapped to the transmitter's slot: every
   node transmitted on whole-second PPS edges at a fixed phase of a 30 s cycle (in March 2020 one node at 1 s and one
   at 16 s past each half minute; a third, when there was one, shared the 1 s phase in other cycles). The phase of a
   node in an experiment is its most common transmit second modulo 30.
2. A node transmitted in an experiment from its first to its last transmission heard by anyone, in every cycle of
   that span (cycles that nobody heard are transmissions missed at every receiver).
3. A node listened in an experiment if it received anything in it.
4. A link's opportunities are the scheduled transmissions of its transmitter in the experiments where its receiver
   listened; its receptions are the events of that link (one per transmission). rate = receptions / opportunities.

Excess loss (`calibrate_links`): for a link of a scenario, the loss to add to the ray model (beyond its ice
reflection loss, noise and fading) so that the probability that a beacon's rate-0 cycle (cycle init and data, the
two packets a field reception needed) is received equals the field rate. The probability is estimated by Monte Carlo
through the simulator's own receiver (receiver.py) at the link's geometry, with the scenario's noise and fading
processes sampled every `DRAW_SPACING_S`; the same random draws are used for every trial loss, so the estimate falls
monotonically with the loss and bisection finds it. Run `python -m hwsim.calibrate` to print the `[[link]]` table
for the scenario file.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
from dataclasses import dataclass
from pathlib import Path

from onboard import default_data_dir, read_modem_events

CYCLE_S = 30.0


@dataclass(frozen=True)
class LinkRate:
    tx: str
    rx: str
    received: int
    transmitted: int  # the transmitter's scheduled transmissions while the receiver listened

    @property
    def rate(self) -> float:
        return self.received / self.transmitted if self.transmitted else float("nan")


def _epoch(text: str) -> float:
    import datetime as dt

    return dt.datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()


def field_link_rates(events_csv: str | Path) -> dict[tuple[str, str], LinkRate]:
    """Per directed link (lower-case node names): receptions and scheduled transmissions of the field record."""
    events = read_modem_events(events_csv)
    by_experiment = collections.defaultdict(list)
    for event in events:
        by_experiment[event.experiment].append(event)
    received = collections.Counter()
    transmitted = collections.Counter()
    for rows in by_experiment.values():
        sent = collections.defaultdict(set)  # node -> transmit seconds heard
        listeners = {e.rx_node.lower() for e in rows}
        raw = [(e.tx_node.lower(), e.rx_node.lower(), _epoch(e.utc_time) - e.owtt_s) for e in rows]
        phase = {}
        for node in {tx for tx, _, _ in raw}:
            seconds = collections.Counter(round(t) % CYCLE_S for n, _, t in raw if n == node)
            phase[node] = seconds.most_common(1)[0][0]
        heard = set()
        for tx, rx, t in raw:
            slot = phase[tx] + CYCLE_S * round((t - phase[tx]) / CYCLE_S)  # the slot instant of this transmission
            sent[tx].add(slot)
            heard.add((tx, rx, slot))
        for tx, rx, _ in heard:
            received[(tx, rx)] += 1
        for tx, slots in sent.items():
            cycles = int(round((max(slots) - min(slots)) / CYCLE_S)) + 1
            for rx in listeners - {tx}:
                transmitted[(tx, rx)] += cycles
    return {link: LinkRate(link[0], link[1], received[link], n) for link, n in sorted(transmitted.items())}


# --- the simulated rate of a link ------------------------------------------------------------------------------------

def _link_success(sim, tx: str, rx: str, excess_db: float, draws: list, seed: int) -> float:
    """Fraction of beacon cycles (cycle init then data) received on tx -> rx with `excess_db` of loss, over `draws`
    (per cycle: time, fading of both packets, and the receiver's random numbers), through the simulator's receiver
    with a noise process of its own, seeded alike on every call (common random numbers across trial losses)."""
    from .channel import band_noise_db
    from .fading import Noise
    from .packets import Packet
    from .receiver import Arrival, Receiver

    source, node = sim.nodes[tx].spec, sim.nodes[rx]
    channel, modem_spec = sim.scenario.channel, sim.scenario.modem
    multipath = sim.channel.trace(source.position(0.0), source.tx_depth_m, node.spec.position(0.0), node.spec.rx_depth_m)
    if multipath is None:
        return 0.0
    payload = 12  # a BeaconPing
    init = Packet("cycle_init", source.modem_id, 0, 0, duration_s=modem_spec.mini_packet_s)
    data = Packet("data", source.modem_id, 0, 0, (b"\0" * payload,), num_bytes=payload, duration_s=modem_spec.packet_duration_s(0, payload))
    ok = 0
    base = node.receiver
    noise = Noise(band_noise_db(channel), channel, sim.clock.start, seed, f"calibrate:{rx}")
    for t, fades, rng in draws:
        receiver = Receiver(base.name, noise, base.threshold_db, base.detection_rule, base.fsk_window_s, base.psk_window_s,
                            base.fsk_doppler_mps, base.psk_doppler_mps, rng, perfect=base.perfect)
        start = t
        good = True
        for packet, fade in zip((init, data), fades):
            gain = fade - excess_db
            arrival = Arrival(0, packet, tx, rx, multipath, (0, 0), (0, 0), channel.source_level_db, gain, 0.0, packet.duration_s,
                              start, start + packet.duration_s, start + packet.duration_s + multipath.spread_s)
            if receiver.begin(arrival, start, None) is not None:
                good = False
                break
            outcome = receiver.finish(arrival, node.modem.decode_spec(packet), False)
            if outcome.fate != "detected":
                good = False
                break
            start = arrival.end_s + modem_spec.fsk_gap_s + 0.06  # the data follows (host and command latency)
        ok += good
    return ok / len(draws)


DRAW_SPACING_S = 300.0  # calibration cycles this far apart sample the slow noise and fading nearly independently


def _draws(sim, tx: str, rx: str, n: int, seed: int) -> list:
    """n beacon cycles `DRAW_SPACING_S` apart: the receiver's noise and the link's fading sampled at those times."""
    from .fading import LinkFading, stream

    fading = LinkFading(sim.scenario.channel, sim.clock.start, seed, tx, rx)
    rng_master = stream(seed, "calibrate", tx, rx)
    draws = []
    for k in range(n):
        t = sim.clock.start + 60.0 + DRAW_SPACING_S * k
        fades = (fading.gain_db(t), fading.gain_db(t + 0.5))
        draws.append((t, fades, _FrozenRandom(rng_master)))
    return draws


class _FrozenRandom:
    """A fixed list of uniform draws replayed on each trial (common random numbers across trial losses)."""

    def __init__(self, rng):
        self.values = [rng.random() for _ in range(8)]
        self.i = 0

    def random(self) -> float:
        value = self.values[self.i % len(self.values)]
        self.i += 1
        return value

    def reset(self) -> "_FrozenRandom":
        self.i = 0
        return self


def simulated_rate(sim, tx: str, rx: str, excess_db: float, n: int = 600, seed: int = 1) -> float:
    draws = _draws(sim, tx, rx, n, seed)
    return _link_success(sim, tx, rx, excess_db, [(t, f, r.reset()) for t, f, r in draws], seed)


def calibrate_link(sim, tx: str, rx: str, target: float, n: int = 600, seed: int = 1, low_db: float = -20.0,
                   high_db: float = 80.0) -> float:
    """The excess loss (dB) at which the link's simulated cycle success equals `target` (bisection)."""
    draws = _draws(sim, tx, rx, n, seed)

    def rate(excess):
        return _link_success(sim, tx, rx, excess, [(t, f, r.reset()) for t, f, r in draws], seed)

    target = min(max(target, 0.5 / n), 1.0 - 0.5 / n)
    if rate(low_db) < target:
        return low_db
    if rate(high_db) > target:
        return high_db
    for _ in range(14):
        mid = 0.5 * (low_db + high_db)
        if rate(mid) > target:
            low_db = mid
        else:
            high_db = mid
    return round(0.5 * (low_db + high_db), 1)


def calibrate_links(sim, rates: dict, min_transmissions: int = 30) -> dict:
    """Excess loss per link of the scenario that has a field rate with enough transmissions behind it."""
    names = set(sim.nodes)
    out = {}
    for (tx, rx), rate in rates.items():
        if tx in names and rx in names and rate.transmitted >= min_transmissions:
            out[(tx, rx)] = calibrate_link(sim, tx, rx, rate.rate)
    return out


def main(argv=None) -> int:
    from .scenario import load_scenario
    from .sim import Simulator

    parser = argparse.ArgumentParser(description="print the ICEX20 field link rates and the calibrated [[link]] table")
    parser.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "firmware_configs" / "scenarios" / "icex20.toml"))
    parser.add_argument("--data", default=None, help="ICEX20 data folder")
    args = parser.parse_args(argv)
    data = Path(args.data) if args.data else default_data_dir()
    rates = field_link_rates(data / "modem_events.csv")
    scenario = load_scenario(args.scenario)
    scenario = dataclasses.replace(scenario, links=())  # calibrate from the ray model alone
    sim = Simulator(scenario, data_dir=data)
    try:
        losses = calibrate_links(sim, rates)
    finally:
        sim.close()
    for (tx, rx), rate in rates.items():
        loss = losses.get((tx, rx))
        if loss is None:
            print(f"# {tx} -> {rx}: {rate.received}/{rate.transmitted} in the field: too few transmissions to calibrate")
            continue
        print("[[link]]")
        print(f'tx = "{tx}"\nrx = "{rx}"\nexcess_loss_db = {loss}')
        print(f"field_received = {rate.received}\nfield_transmitted = {rate.transmitted}   # rate {rate.rate:.3f}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
