"""`vo log replay`: feed a daemon log's travel times back through ranging and navigation.

The log holds every input the daemon ranged on (`owtt` records: beacon, position, depths, OWTT, the seed q-hat it
used, the profile hash), every environment change (`environment` records), every dead-reckoning velocity and position
fix (`velocity`, `fix` records), so a replay rebuilds the Virtual Ocean the vehicle held at each moment and runs the
daemon's own `VehiclePipeline` (pipeline.py) on them: the same seeds from the same filter, the same `Ranger` (with a
generous budget: a replay has time), the same sigmas, in the same order. It compares with the `range` and `nav`
records the daemon wrote: ranges the daemon computed in time come out identical, and so do the seeds and positions;
ranges it had to give as budget fallbacks come out as the estimate it had no time for, and are counted apart. With
`sound_speed_mps` the ranges are OWTT x that speed instead: what a vehicle without a Virtual Ocean would have
navigated on.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from pathlib import Path

from ..ocean import VirtualOcean
from .config import DaemonConfig, load_config
from .pipeline import VehiclePipeline
from .ranging import RangeRecord, RangeRequest, Ranger
from .recorder import LogReader, RecorderError
from .state import EnvironmentState, load_eof_sets, ocean_of

__all__ = ["ReplayResult", "replay_log"]


@dataclass
class ReplayResult:
    ranges: list[dict] = field(default_factory=list)
    navs: list[dict] = field(default_factory=list)
    compared: int = 0  # ranges with a logged counterpart that the daemon computed in time
    identical: int = 0  # of which equal to 1 mm
    max_range_difference_m: float = 0.0
    budget_fallbacks_in_log: int = 0
    navs_compared: int = 0  # positions with a logged counterpart (same time and beacon)
    max_position_difference_m: float = 0.0
    seeds_compared: int = 0  # seeds q-hat recomputed by the replay's filter, against the logged ones
    max_seed_difference_m: float = 0.0
    environment_changes: int = 0
    tail: str = ""

    def summary(self) -> dict:
        return {"ranges": len(self.ranges), "navs": len(self.navs), "compared": self.compared,
                "identical": self.identical, "max_range_difference_m": self.max_range_difference_m,
                "budget_fallbacks_in_log": self.budget_fallbacks_in_log, "navs_compared": self.navs_compared,
                "max_position_difference_m": self.max_position_difference_m, "seeds_compared": self.seeds_compared,
                "max_seed_difference_m": self.max_seed_difference_m,
                "environment_changes": self.environment_changes, "log_tail": self.tail}


class _Oceans:
    """The Virtual Ocean for each environment state, built once per state."""

    def __init__(self, config: DaemonConfig, vo_dir: Path | None):
        self.config = config
        self.eof_sets = load_eof_sets(vo_dir or config.environment.vo_dir)
        self._cache: dict[str, VirtualOcean] = {}

    def of(self, state: dict) -> VirtualOcean:
        state = EnvironmentState.from_json(state)
        key = repr((state.eof_set_id, state.weights, tuple(state.base_offsets.items())))
        if key not in self._cache:
            env = self.config.environment
            if state.eof_set_id not in self.eof_sets:
                raise RecorderError(f"the log's EOF set 0x{state.eof_set_id:08x} is not among the VO files loaded")
            self._cache[key] = ocean_of(state, self.eof_sets[state.eof_set_id], env.bottom_depth_m, env.interpolation)
        return self._cache[key]


class _WaitingRanger:
    """A `Ranger` used one request at a time: submit, then wait for its worker's outcome."""

    def __init__(self, criterion: str):
        self._ready = threading.Event()
        self.ranger = Ranger(budget_s=60.0, criterion=criterion, on_ready=self._ready.set)

    def range(self, request: RangeRequest):
        self._ready.clear()
        self.ranger.submit(request)
        while True:
            records = self.ranger.poll()
            if records:
                return records[0]
            self._ready.wait(0.5)
            self._ready.clear()

    def close(self) -> None:
        self.ranger.close()


def replay_log(path: str | Path, vo_dir: Path | None = None, sound_speed_mps: float | None = None,
               config_path: Path | None = None) -> ReplayResult:
    reader = LogReader(path)
    result = ReplayResult()
    records = list(reader.records(["event", "owtt", "range", "nav", "environment", "velocity", "fix"]))
    start = next((r.data for r in records if r.kind == "event" and r.data.get("what") == "start"), None)
    if start is None:
        raise RecorderError(f"{path}: no start record: not a daemon log")
    config = load_config(config_path or start["config"])
    if sound_speed_mps is not None and not (math.isfinite(sound_speed_mps) and sound_speed_mps > 0):
        raise RecorderError(f"sound speed must be a positive number of m/s, got {sound_speed_mps}")
    oceans = None if sound_speed_mps is not None else _Oceans(config, vo_dir)
    state = start["environment"]
    pipeline = VehiclePipeline(config)
    ranger = None if oceans is None else _WaitingRanger(config.ranging.criterion)
    logged = {r.data["request"]: r.data for r in records if r.kind == "range"}
    logged_navs = {(r.data["t_s"], r.data.get("beacon")): r.data for r in records if r.kind == "nav"}
    ranged: dict[int, tuple[dict, RangeRecord]] = {}  # request -> (its inputs, the replayed range), until navigated
    try:
        for record in records:
            data = record.data
            if record.kind == "environment" and data.get("changed"):
                state = data["state"]
                result.environment_changes += 1
            elif record.kind == "event" and data.get("what") == "nav_initialised":
                pipeline.nav.initialize(data["t_s"], data["x_m"], data["y_m"], data["sigma_m"])
            elif record.kind == "velocity":
                pipeline.nav.update_velocity(data["t_s"], data["vx_mps"], data["vy_mps"], data["sigma_mps"])
            elif record.kind == "fix":
                pipeline.nav.update_fix(data["t_s"], data["x_m"], data["y_m"], data["sigma_m"])
            elif record.kind == "owtt":
                inputs, range_record = _range_one(data, state, oceans, pipeline, ranger, sound_speed_mps, logged, result)
                ranged[data["request"]] = (inputs, range_record)
                if data["request"] not in logged:  # the log ends before its range: navigate on it now
                    _navigate(*ranged.pop(data["request"]), pipeline, logged_navs, result)
            elif record.kind == "range" and data["request"] in ranged:
                # The daemon navigated when the range came back, after any velocity that arrived meanwhile: so here.
                _navigate(*ranged.pop(data["request"]), pipeline, logged_navs, result)
    finally:
        if ranger is not None:
            ranger.close()
    result.tail = reader.tail.state if reader.tail else ""
    return result


def _range_one(owtt: dict, state: dict, oceans, pipeline, ranger, sound_speed_mps, logged, result) -> tuple[dict, RangeRecord]:
    """The inputs and the range of one logged OWTT (seeded by the replay's own filter), compared with the daemon's."""
    if sound_speed_mps is not None:
        inputs = dict(owtt)
        record = RangeRecord(owtt["request"], owtt["beacon"], owtt["t_s"], owtt["owtt_s"], owtt["owtt_s"] * sound_speed_mps,
                             sound_speed_mps, math.nan, "fixed", -1, None, None, 0.0, "", owtt["seed_range_m"],
                             owtt["source_depth_m"], owtt["receiver_depth_m"])
        return inputs, record
    measured = pipeline.measure(owtt["beacon"], owtt["t_s"], owtt["owtt_s"], owtt["tx_utc_s"], owtt["beacon_x_m"],
                                owtt["beacon_y_m"], owtt["source_depth_m"], owtt["receiver_depth_m"], oceans.of(state))
    result.seeds_compared += 1
    result.max_seed_difference_m = max(result.max_seed_difference_m,
                                       abs(measured.inputs["seed_range_m"] - owtt["seed_range_m"]))
    record = ranger.range(measured.request)
    original = logged.get(owtt["request"])
    if original is not None:
        if original.get("reason") == "budget":
            result.budget_fallbacks_in_log += 1
        else:
            result.compared += 1
            difference = abs(original["range_m"] - record.range_m)
            result.identical += difference <= 1e-3
            result.max_range_difference_m = max(result.max_range_difference_m, difference)
    return dict(measured.inputs, request=owtt["request"]), record


def _navigate(inputs: dict, record: RangeRecord, pipeline, logged_navs, result) -> None:
    step = pipeline.navigate(record, inputs)
    result.ranges.append({"kind": "range", "request": inputs["request"], "beacon": inputs["beacon"], "t_s": inputs["t_s"],
                          "tx_utc_s": inputs["tx_utc_s"], "owtt_s": inputs["owtt_s"], "range_m": record.range_m,
                          "group_velocity_mps": record.group_velocity_mps, "fallback": record.fallback,
                          "nav_outcome": step.outcome, "nav_accepted": step.counter == "nav_updates"})
    if step.estimate is not None:
        e = step.estimate
        result.navs.append({"kind": "nav", "t_s": inputs["t_s"], "x_m": e.x_m, "y_m": e.y_m, "vx_mps": e.vx_mps,
                            "vy_mps": e.vy_mps, "sigma_h_m": e.sigma_h_m, "outcome": step.outcome})
        original = logged_navs.get((inputs["t_s"], inputs["beacon"]))
        if original is not None:
            difference = math.hypot(original["x_m"] - e.x_m, original["y_m"] - e.y_m)
            result.navs_compared += 1
            result.max_position_difference_m = max(result.max_position_difference_m, difference)
