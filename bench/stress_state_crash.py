"""Crash stress run for the environment state: `kill -9` the applying process at random moments, restart, check.

A child process loads the VO files, resumes its `EnvironmentKeeper` and applies a stream of authenticated
commands (mostly EnvironmentUpdate with all weights, sometimes EnvironmentSelect of the other set). Before each
command it prints ``try SEQ HASH`` (the state the command would make), and right after `handle` returns ACCEPTED
it prints ``acked SEQ HASH``. The parent kills it with SIGKILL after a random delay, restarts it and checks the
state it resumes (``resumed SEQ HASH``, and the parent's own `StateStore.load`):

    resumed == the last acked, or == the last tried after it (persisted, killed before it could print).

Anything else (an older state, a mix, a corrupt file, a fallback to the previous copy) is a failure.
The state directory is on the worktree's disk (not tmpfs), so fsync does real work.

Run: nice .venv/bin/python bench/stress_state_crash.py [--kills 100] [--max-delay 0.4] [--seed 1]
"""

from __future__ import annotations

import argparse
import random
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KEY = b"stress-test-key-0123456789abcdef"


def make_vo_dir(directory: Path, data_dir: Path) -> None:
    from onboard.acoustics.vofile import EofSet, read_vo_file, write_vo_file

    directory.mkdir(parents=True, exist_ok=True)
    shutil.copy(data_dir / "eeof_itp_2013.nc", directory / "eeof_itp_2013.nc")
    base = read_vo_file(directory / "eeof_itp_2013.nc")
    other = EofSet(base.depth_m, base.baseval_mps + 1.0, base.eofs, base.kde_weight_mps, base.kde_density,
                   name="shifted")
    write_vo_file(other, directory / "shifted.nc")


# ------------------------------------------------------------------------------------------------ the child

def child(state_dir: Path, vo_dir: Path, seed: int) -> None:
    from codec.bits import Authenticator, Codec
    from codec.messages import load_project_messages
    from onboard.daemon import EnvironmentKeeper, EnvironmentState, StateStore, load_eof_sets, weight_bounds, weights_hash16

    sets = load_eof_sets(vo_dir)
    first = min(sets)
    keeper = EnvironmentKeeper(sets, StateStore(state_dir, KEY), Authenticator(KEY),
                               initial=EnvironmentState(first, (0.0,) * sets[first].num_eofs))
    state = keeper.state
    if keeper.resume_problem:
        print(f"problem {keeper.resume_problem}", flush=True)
    print(f"resumed {state.sequence} {state.eof_set_id} {state.weights_hash}", flush=True)
    signer = Codec(load_project_messages(), authenticator=Authenticator(KEY))
    rng = random.Random(seed)
    while True:
        state = keeper.state
        sequence = 0 if state.sequence is None else (state.sequence + 1) % 256
        now_s = time.time()
        if rng.random() < 0.1:
            set_id = rng.choice(sorted(sets))
            name, values = "EnvironmentSelect", {"eof_set_id": set_id, "sequence": sequence, "time": now_s}
            expected = weights_hash16(set_id, (0.0,) * sets[set_id].num_eofs)
        else:
            set_id = state.eof_set_id
            weights = [round(rng.uniform(low, high), 3) for low, high in weight_bounds(sets[set_id], 0.0)]
            name = "EnvironmentUpdate"
            values = {"eof_set_id": set_id, "sequence": sequence, "time": now_s,
                      "weights": [{"index": i + 1, "weight": w} for i, w in enumerate(weights)]}
            expected = weights_hash16(set_id, weights)
        print(f"try {sequence} {set_id} {expected}", flush=True)
        decision = keeper.handle_frame(signer.encode(name, values), now_s)
        if decision.result != "ACCEPTED":
            print(f"rejected {sequence} {decision.result} {decision.reason}", flush=True)
            sys.exit(3)
        print(f"acked {sequence} {set_id} {decision.state.weights_hash}", flush=True)


# ------------------------------------------------------------------------------------------------ the parent

def run_child(state_dir: Path, vo_dir: Path, seed: int) -> tuple[subprocess.Popen, list[str], threading.Event]:
    process = subprocess.Popen([sys.executable, __file__, "--child", str(state_dir), str(vo_dir), "--seed", str(seed)],
                               stdout=subprocess.PIPE, text=True, cwd=ROOT)
    lines: list[str] = []
    resumed = threading.Event()

    def read() -> None:
        for line in process.stdout:
            lines.append(line.split())
            if line.startswith("resumed"):
                resumed.set()
    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    process.reader = thread  # joined after the kill
    return process, lines, resumed


def parse(words: list[str]) -> tuple:
    return (None if words[1] == "None" else int(words[1]), int(words[2]), int(words[3]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", nargs=2, metavar=("STATE_DIR", "VO_DIR"), help=argparse.SUPPRESS)
    parser.add_argument("--kills", type=int, default=100)
    parser.add_argument("--max-delay", type=float, default=0.4, help="kill after U(0, this) s of applying")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--data", default=str(ROOT / "onboard" / "data" / "icex20"), help="the ICEX20 data folder")
    args = parser.parse_args()
    if args.child:
        child(Path(args.child[0]), Path(args.child[1]), args.seed)
        return 0

    from onboard.daemon import StateFileError, StateStore

    work = Path(tempfile.mkdtemp(prefix="stress-state-", dir=ROOT))
    rng = random.Random(args.seed)
    counts = {"kills": 0, "verified": 0, "equal_last_acked": 0, "equal_later_unprinted": 0, "mismatch": 0,
              "acked_total": 0, "fallbacks": 0}
    try:
        vo_dir, state_dir = work / "vo", work / "state"
        make_vo_dir(vo_dir, Path(args.data))
        last_acked, last_tried = None, None  # (sequence, set id, hash)
        for round_number in range(args.kills + 1):
            try:
                loaded = StateStore(state_dir, KEY).load()  # before the child runs: it changes the file at once
                on_disk = (loaded.sequence, loaded.eof_set_id, loaded.weights_hash) if loaded else None
            except StateFileError as exc:
                on_disk = f"unreadable: {exc}"
            process, lines, resumed = run_child(state_dir, vo_dir, args.seed * 1000 + round_number)
            if not resumed.wait(30):
                raise SystemExit(f"child did not start: {process.poll()}")
            head = next(words for words in lines if words[0] in ("resumed", "problem"))
            if head[0] == "problem":
                counts["fallbacks"] += 1
                print(f"round {round_number}: resume problem: {' '.join(head[1:])}")
            resumed_state = parse(next(words for words in lines if words[0] == "resumed"))
            if round_number:
                ok_acked = resumed_state == last_acked
                ok_later = last_tried is not None and resumed_state == last_tried
                if (ok_acked or ok_later) and on_disk == resumed_state:
                    counts["verified"] += 1
                    counts["equal_last_acked" if ok_acked else "equal_later_unprinted"] += 1
                else:
                    counts["mismatch"] += 1
                    print(f"round {round_number}: MISMATCH resumed {resumed_state}, on disk {on_disk},"
                          f" last acked {last_acked}, last tried {last_tried}")
            last_acked, last_tried = resumed_state, None  # what this run starts from is the baseline now
            if round_number == args.kills:
                process.kill()
                process.wait()
                break
            time.sleep(rng.uniform(0.0, args.max_delay))
            process.kill()  # SIGKILL
            process.wait()
            process.reader.join(5)
            counts["kills"] += 1
            tried_after_ack = None
            for words in lines:
                if words[0] == "acked":
                    last_acked = parse(words)
                    counts["acked_total"] += 1
                    tried_after_ack = None
                elif words[0] == "try":
                    tried_after_ack = parse(words)
                elif words[0] == "rejected":
                    raise SystemExit(f"round {round_number}: the child's command was rejected: {' '.join(words)}")
            last_tried = tried_after_ack
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"kill -9 runs: {counts['kills']}; restarts verified: {counts['verified']}"
          f" (resumed the last acked state: {counts['equal_last_acked']}, a later persisted but unprinted one:"
          f" {counts['equal_later_unprinted']}); mismatches: {counts['mismatch']}; fallbacks to the previous copy:"
          f" {counts['fallbacks']}; updates acked in total: {counts['acked_total']}")
    return 1 if counts["mismatch"] or counts["fallbacks"] else 0


if __name__ == "__main__":
    sys.exit(main())
