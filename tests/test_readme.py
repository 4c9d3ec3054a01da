"""README.md stays true: every command in its ```bash blocks runs and exits 0.

A command runs exactly as written unless it is listed below: in RUN_AS (it shows placeholders, or runs until stopped,
or takes minutes) with the concrete command run instead, or in SKIP with the reason it cannot run in a test. A README
command in neither list must run as written, so a new one is checked the day it is added.
"""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VO = "onboard/data/icex20"

# Commands that cannot run inside the suite (matched by prefix, so a variant of the same command is covered too).
SKIP = {
    "bash scripts/test.sh": "the test suite itself: it would run itself (CI runs it)",
    "bash scripts/demo.sh": "vo demo: minutes of wall time (see `.venv/bin/vo demo` below)",
    "bash scripts/replay.sh": "writes out/ inside the checkout and replays all 1294 events; its steps run here as"
                              " `vo warmup` and the replay with --csv/--plot on 3 events, tests/test_replay.py replays"
                              " every event and tests/test_packaged_data.py loads the data from a clone",
    ".venv/bin/vo onboard": "the vehicle daemon needs a modem (a serial device) and runs until stopped;"
                            " tests/test_daemon_*.py run it against hwsim",
    ".venv/bin/vo demo": "hwsim, the daemon and the console for 30 simulated minutes (minutes of wall time);"
                         " tests/test_demo.py runs it for 12 simulated minutes",
    ".venv/bin/vo log show|export|replay": "needs a daemon log: tests/test_daemon_recorder.py writes and reads one,"
                                           " and tests/test_demo.py replays the log of its run",
}

# README command -> the concrete command run instead ({tmp}: a fresh folder, {vo}: the packaged data folder).
RUN_AS = {
    ".venv/bin/vo replay [--seeds gps,insitu] [--profiles baseline,weighted,hycom]"
    " [--arrivals bellhop,exact,exact1|both|all] [--compare A,B] [--json] [--csv F] [--plot F.png] [--limit N]":
        ".venv/bin/vo replay --seeds gps,insitu --profiles baseline,weighted,hycom --arrivals all --compare exact1,exact"
        " --bootstrap 200 --csv {tmp}/e.csv --plot {tmp}/e.png --limit 3",
    ".venv/bin/vo topside [--port DEVICE] [--key FILE] [--vo-dir DIR] [--script FILE] [--json] [--yes] [--tx-slot C,S,N,E]":
        ".venv/bin/vo topside --vo-dir {vo} --script {tmp}/cast.vo --json --state-dir {tmp}",
    ".venv/bin/vo nmea check FILE": ".venv/bin/vo nmea check {tmp}/sentences.txt",
    ".venv/bin/vo hwsim --scenario firmware_configs/scenarios/icex20.toml --speed 10 --truth run/truth.jsonl"
    " --banner-on-open":
        ".venv/bin/vo hwsim --scenario firmware_configs/scenarios/icex20.toml --speed 10 --truth {tmp}/truth.jsonl"
        " --banner-on-open --duration 5 --run-dir {tmp}/run",
    ".venv/bin/vo hwsim --scenario firmware_configs/scenarios/icex20.toml --speed 10":
        ".venv/bin/vo hwsim --scenario firmware_configs/scenarios/icex20.toml --speed 10 --duration 5 --run-dir {tmp}",
    ".venv/bin/vo hwsim --scenario firmware_configs/scenarios/icex20.toml --speed 1000 --replay"
    " onboard/data/icex20/modem_events.csv":
        ".venv/bin/vo hwsim --scenario firmware_configs/scenarios/icex20.toml --speed 1000 --replay"
        " onboard/data/icex20/modem_events.csv --duration 60 --run-dir {tmp}",
    ".venv/bin/vo fieldtest [--node north|south|east|west|all] [--profile weighted|baseline] [--fixes gps|none]"
    " [--velocity none|zero] [--speed 200] [--events N] [--until UTC] [--json]":
        ".venv/bin/vo fieldtest --node north --events 20 --no-offline --out {tmp}",
    ".venv/bin/vo eof build PROFILES... -o SET.nc [--k K] [--smooth sgolay|loess] [--split] [--dask [SCHEDULER]]"
    " [--figures DIR] [--json]":
        ".venv/bin/vo eof build {vo}/ctd_casts.csv -o {tmp}/casts.nc --json --quiet",
    ".venv/bin/vo eof benchmarks PROFILES... --vo SET.nc [--clusters 2] [--bootstrap 1000] [--cloud 100]"
    " [--out BOOT.csv]":
        ".venv/bin/vo eof benchmarks {vo}/ctd_casts.csv --vo {vo}/eeof_itp_2013.nc --bootstrap 50 --cloud 3"
        " --out {tmp}/boot.csv --quiet",
    ".venv/bin/vo duct PROFILES... [--csv F] [--figures DIR] [--json]":
        ".venv/bin/vo duct {vo}/ctd_casts.csv --csv {tmp}/duct.csv --json --quiet",
    # Benchmarks print figures over minutes; that each one starts (imports, options) is what a test can check.
    ".venv/bin/python bench/bench_gvel.py": ".venv/bin/python bench/bench_gvel.py --help",
    ".venv/bin/python bench/bench_daemon.py": ".venv/bin/python bench/bench_daemon.py --help",
    ".venv/bin/python bench/stress_state_crash.py --kills 100": ".venv/bin/python bench/stress_state_crash.py --help",
    ".venv/bin/python bench/stress_daemon_crash.py --kills 100": ".venv/bin/python bench/stress_daemon_crash.py --help",
    ".venv/bin/python bench/stress_daemon_faults.py [--minutes 60]": ".venv/bin/python bench/stress_daemon_faults.py --help",
    ".venv/bin/python bench/bench_codec.py": ".venv/bin/python bench/bench_codec.py --help",
    ".venv/bin/python bench/bench_hwsim.py": ".venv/bin/python bench/bench_hwsim.py --help",
    ".venv/bin/python bench/bench_eof.py": ".venv/bin/python bench/bench_eof.py --help",
    ".venv/bin/python bench/bench_eof_dask.py": ".venv/bin/python bench/bench_eof_dask.py --help",
    # BELLHOP is not a dependency (bench/validate_bellhop.py explains where to get it).
    ".venv/bin/python bench/validate_bellhop.py --bellhop PATH/bellhop.exe":
        ".venv/bin/python bench/validate_bellhop.py --help",
}


def readme_commands() -> list[str]:
    """Each command line of README's ```bash blocks, without its trailing comment."""
    commands = []
    for block in re.findall(r"^```bash\n(.*?)^```", (ROOT / "README.md").read_text(), re.M | re.S):
        for line in block.splitlines():
            line = re.split(r"\s+#\s", line, maxsplit=1)[0].strip()
            if line and not line.startswith("#"):
                commands.append(line)
    return commands


def _skip_reason(command: str) -> str | None:
    return next((reason for prefix, reason in SKIP.items() if command.startswith(prefix)), None)


def test_every_listed_command_is_still_in_the_readme():
    commands = readme_commands()
    assert len(commands) >= 20
    stale = [c for c in RUN_AS if c not in commands]
    assert not stale, f"RUN_AS lists commands README no longer shows: {stale}"
    assert not [c for c in RUN_AS if _skip_reason(c)], "a command is both skipped and run"


def _prepare(tmp: Path) -> None:
    (tmp / "cast.vo").write_text("cast 2\nhelp cast\n")  # the console's first step; a rank takes a minute
    (tmp / "sentences.txt").write_text("$CACFG,RXP,1*2B\n$CACFG,REV,1*30\n$CACFG,SRC,16*05\n")


@pytest.mark.parametrize("command", readme_commands())
def test_readme_command(command, tmp_path):
    reason = _skip_reason(command)
    if reason:
        pytest.skip(reason)
    _prepare(tmp_path)
    concrete = RUN_AS[command].format(tmp=tmp_path, vo=VO) if command in RUN_AS else command
    words = shlex.split(concrete)
    # The suite's own interpreter and its vo (normally .venv/bin's, as README says).
    bindir = Path(sys.executable).parent
    words = [str(bindir / w[len(".venv/bin/"):]) if w.startswith(".venv/bin/") else w for w in words]
    completed = subprocess.run(words, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, f"{concrete}\n{completed.stdout[-1500:]}\n{completed.stderr[-1500:]}"
