"""The scenario's `[faults]` as they happen: ptys closed and reopened, a stalled port, a lost PPS, garbage lines.
The fault half of `Simulator` (its state lives there); each fault writes an `event` to the truth file."""

from __future__ import annotations

import selectors


class FaultInjection:
    """Schedules the scenario's faults on the nodes they apply to."""

    def _schedule_faults(self) -> None:
        faults, start = self.scenario.faults, self.clock.start
        chosen = [n for n in self.nodes.values() if n.faulty]
        for at in faults.reopen_pty_at_s:
            self.schedule(start + at, lambda: self._reopen(chosen))
        if faults.stall:
            begin, length = faults.stall
            self.schedule(start + begin, lambda: self._set_stalled(chosen, True))
            self.schedule(start + begin + length, lambda: self._set_stalled(chosen, False))
        if faults.lose_pps_at_s is not None:
            self.schedule(start + faults.lose_pps_at_s, lambda: self._lose_pps(chosen, faults.clock_skew_ppm))
        elif faults.clock_skew_ppm:
            for node in chosen:
                node.modem.clock.lose_pps(self.now(), faults.clock_skew_ppm)
        if faults.garbage_line_interval_s > 0:
            self.schedule(start + faults.garbage_line_interval_s, lambda: self._garbage(chosen))

    def _event(self, nodes, what: str, detail=None) -> None:
        for node in nodes:
            self.truth.write("event", t_s=self.now(), node=node.spec.name, what=what, detail=detail)

    def _reopen(self, nodes) -> None:
        self._event(nodes, "reopen_pty")
        for node in nodes:
            self.selector.unregister(node.port.master)
            node.port.reopen()
            self.selector.register(node.port.master, selectors.EVENT_READ, node.spec.name)
        self.write_port_map(self.map_path)

    def _set_stalled(self, nodes, stalled: bool) -> None:
        self._event(nodes, "stall" if stalled else "unstall")
        for node in nodes:
            node.port.stalled = stalled
            if not stalled:
                node.port.flush()

    def _lose_pps(self, nodes, drift_ppm: float) -> None:
        self._event(nodes, "lose_pps", {"drift_ppm": drift_ppm})
        for node in nodes:
            node.modem.clock.lose_pps(self.now(), drift_ppm)

    def _garbage(self, nodes) -> None:
        for node in nodes:
            junk = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(1, 40)))
            node.port.write(junk + b"$CAGAR,not a real sentence*00\r\n")
        self.schedule(self.now() + self.scenario.faults.garbage_line_interval_s, lambda: self._garbage(nodes))
