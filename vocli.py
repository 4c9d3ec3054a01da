"""The `vo` command: a lazy table of subcommands, each registered by the package that does its work.

This module is the composition root. `COMMANDS` names each subcommand, the module whose `COMMANDS` table adds its
parser, and its help line; only the chosen subcommand's module is imported (`vo --help` imports none of them), so
`vo gvel` (what the vehicle runs) never imports topside, hwsim or a plotting library. What spans the packages lives
here: `vo warmup` (every package's numba kernels), `vo demo` and `vo fieldtest` (programs run as processes), the
error policy (`_is_project_error`) and the exit statuses.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from onboard.cliargs import POSITIVE as _POSITIVE, number as _number

# name: (the module whose COMMANDS table adds the parser, the help line of `vo --help`)
COMMANDS: dict[str, tuple[str, str]] = {
    "replay": ("topside.cli", "run the group velocity estimator over the ICEX20 modem events"),
    "gvel": ("onboard.cli", "one OWTT to range with the ray-traced group velocity (MBC and NBC)"),
    "vofile": ("onboard.cli", "describe a Virtual Ocean (EOF set) file"),
    "codec": ("codec.cli", "size, encode or decode bit-packed messages (DCCL v4 compatible)"),
    "nmea": ("codec.cli", "check a file of Micro-Modem sentences, one per line (exit 1 if any line is bad)"),
    "hwsim": ("hwsim.cli", "virtual Micro-Modems on ptys joined by a ray-traced acoustic channel"),
    "log": ("onboard.daemon.cli", "show or export a daemon log (msgpack records); `vo log kinds` lists the kinds"),
    "onboard": ("onboard.daemon.cli", "the vehicle daemon: modem, Virtual Ocean, ranging inside a budget, navigation"),
    "demo": ("vocli", "the end-to-end ICEX20 demo: hwsim, the daemon and the topside console, scored on truth"),
    "fieldtest": ("vocli", "the daemon on the ICEX20 field record: one daemon per buoy on hwsim's replay, scored against GPS beside the offline replay and the thesis"),
    "topside": ("topside.cli", "the TDA console: fit a CTD cast, rank EOF weights, send them to the vehicle"),
    "eof": ("topside.eof.cli", "build Virtual Ocean EOF sets from training profiles; benchmark profiles"),
    "duct": ("topside.eof.cli", "Beaufort Lens duct per profile: knee, bottom, kappa, Duda's P, dT, SLD"),
    "warmup": ("vocli", "compile the numba kernels into the on-disk cache"),
}


def _cmd_warmup(args) -> int:
    """Compile every numba kernel into the on-disk cache (first start after install)."""
    import numpy as np

    from onboard import (GroupVelocityConfig, Medium, SoundSpeedProfile, TraceConfig, VirtualOcean,
                         estimate_group_velocity, timefronts, trace_paths)

    profile = SoundSpeedProfile(np.array([0.0, 50.0, 1000.0]), np.array([1440.0, 1445.0, 1460.0]), "warmup")
    config = GroupVelocityConfig(trace=TraceConfig(num_rays=50))
    VirtualOcean.from_profile(profile, 1000.0, "linear").group_velocity(30.0, 30.0, 1000.0, 0.7, config)
    medium = Medium(profile.depth_m, profile.c_mps)
    estimate_group_velocity(medium, 30.0, 30.0, 1000.0, 0.7, config)
    trace_paths(medium, 30.0, [-5.0, 5.0], 500.0)
    timefronts(medium, 30.0, [-5.0, 5.0], [0.1])
    # BELLHOP's arrivals (their own stepping kernels), one receiver and many grids at once.
    from onboard import trace_arrivals_batch

    bellhop = TraceConfig.bellhop_compatible(num_rays=20)
    estimate_group_velocity(medium, 30.0, 30.0, 1000.0, 0.7, GroupVelocityConfig(trace=bellhop))
    trace_arrivals_batch(medium, 30.0, [([900.0], [30.0]), ([1000.0], [40.0])], bellhop)
    # The topside TDA's thesis-mode tracer (its own kernels, a port of the published MATLAB march), where the
    # topside extra is installed (a vehicle's install has no SciPy).
    try:
        from topside.tda.tracing import euler_paths, euler_timefronts, spline_tables

        tables = spline_tables(np.linspace(1440.0, 1460.0, 8), 1.0)
        euler_timefronts(tables, 3.0, [-5.0, 5.0], [0.001], 0.1, 50, 7.0)
        euler_paths(tables, 0, 3.0, [-5.0, 5.0], 0.1, 50, 7.0)
    except ModuleNotFoundError as exc:
        if _EXTRAS.get((exc.name or "").split(".")[0]) != "topside":
            raise
        print(f"numba kernels of onboard compiled and cached (the topside TDA's skipped: no {exc.name})")
        return 0
    print("numba kernels compiled and cached")
    return 0


def _cmd_demo(args) -> int:
    import vodemo

    return vodemo.main(args)


def _cmd_fieldtest(args) -> int:
    import vofieldtest

    return vofieldtest.main(args)


def _add_demo(sub, help_text: str) -> None:
    p = sub.add_parser("demo", help=help_text)
    p.add_argument("--speed", type=float, default=10.0, help="simulated seconds per wall second")
    p.add_argument("--minutes", type=float, default=30.0, help="simulated minutes")
    p.add_argument("--update-at", type=float, default=8.0, help="simulated minute at which the operator sends weights")
    p.add_argument("--cast", type=int, default=None,
                   help="the operator's CTD cast (default: on the twin the last cast before the run, cast 5; with --truth cast N, N)")
    p.add_argument("--truth", nargs="+", default=["twin"], metavar="twin|cast N",
                   help="the truth ocean: 'twin' (default, hwsim/twin.py) or 'cast N' (the frozen single cast N, labelled as such)")
    p.add_argument("--out", default="out", help="folder for the figure and the run's files")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-dead-reckoning", action="store_true",
                   help="navigate on the acoustic ranges alone (no DVL/INS velocity from hwsim)")
    p.set_defaults(func=_cmd_demo)


def _add_fieldtest(sub, help_text: str) -> None:
    p = sub.add_parser("fieldtest", help=help_text)
    p.add_argument("--node", default="all", choices=("north", "south", "east", "west", "all"),
                   help="the buoy(s) whose daemon ranges on what it receives (default: all four)")
    p.add_argument("--profile", default="weighted", choices=("weighted", "baseline"),
                   help="the daemons' profile: the field weights or the EOF set's mean")
    p.add_argument("--fixes", default="none", choices=("gps", "none"),
                   help="gps: the buoy's GPS position as a fix line on its navigation socket at every event")
    p.add_argument("--velocity", default="zero", choices=("none", "zero"),
                   help="zero (default): a zero velocity once a simulated second, what a buoy frozen into the ice"
                        " knows of its motion without outside help; none: no velocity at all")
    p.add_argument("--speed", type=_POSITIVE, default=200.0, help="simulated seconds per wall second (default 200)")
    p.add_argument("--events", type=_number(int, lambda v: v > 0, "a positive integer"),
                   help="only the first N receptions of the record (a short test)")
    p.add_argument("--until", metavar="UTC", help="only receptions up to this UTC time, e.g. 2020-03-10T17:00:00Z")
    p.add_argument("--no-offline", action="store_true", help="skip the offline `vo replay` of the same events")
    p.add_argument("--data", help="ICEX20 data folder (default: $VO_DATA_DIR or the packaged copy)")
    p.add_argument("--out", default="out", help="folder for the run's files (OUT/fieldtest-run)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=_cmd_fieldtest)


def _add_warmup(sub, help_text: str) -> None:
    p = sub.add_parser("warmup", help=help_text)
    p.set_defaults(func=_cmd_warmup)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `vo` parser: `command`'s subparser in full (its module imported), every other one as its help line."""
    parser = argparse.ArgumentParser(prog="vo", description="Virtual Ocean: adaptive acoustic navigation under ice")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_text) in COMMANDS.items():
        if name == command:
            # vocli's own commands by name: run as `python -m vocli`, this module is __main__, not vocli
            add = globals()[f"_add_{name}"] if module == "vocli" else importlib.import_module(module).COMMANDS[name]
            add(sub, help_text)
        else:
            sub.add_parser(name, help=help_text, add_help=False)
    return parser


def _command_of(argv: list[str]) -> str | None:
    """The subcommand a command line asks for (its first word that is no option), if it is one of ours."""
    return next((word for word in argv if not word.startswith("-")), None) if argv else None


def _parse_topside_json(parser: argparse.ArgumentParser, argv: list[str]):
    """Parse `vo topside ... --json`: that call promises JSON objects only on stderr, so argparse's usage error
    (prose, from the main parser or the subcommand's) is caught and printed as one object; the status stays 2."""
    import contextlib
    import io
    import json

    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return parser.parse_args(argv)
    except SystemExit as exc:
        if exc.code in (0, None):
            raise
        lines = captured.getvalue().strip().splitlines()
        message = next((line.split("error: ", 1)[1] for line in reversed(lines) if "error: " in line),
                       " ".join(lines) or "bad arguments")
        usage = " ".join(line.strip() for line in lines if "error: " not in line)
        print(json.dumps({"error": message, "kind": "UsageError", "usage": usage, "exit": 2}), file=sys.stderr,
              flush=True)
        raise SystemExit(2) from None


# Options whose value is a comma-separated list of numbers, which may start with a minus sign.
_LIST_OPTIONS = ("--weights",)


def _joined_list_values(argv: list[str]) -> list[str]:
    """`--weights -6.1,15.4` as `--weights=-6.1,15.4`: argparse would take a value starting with '-' for an option."""
    out = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg in _LIST_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") and _looks_numeric(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def _looks_numeric(text: str) -> bool:
    try:
        float(text.split(",")[0])
    except ValueError:
        return False
    return True


# Each package's root error, by the module that defines it.
_ROOT_ERRORS = {"codec.errors": "WireError", "onboard.errors": "OnboardError", "topside.errors": "TopsideError",
                "hwsim.errors": "HwsimError"}


def _is_project_error(exc: BaseException) -> bool:
    """An error under one of the packages' roots (bad input, a malformed file: the user's to fix), or a file that
    cannot be read. Anything else is our bug. A root whose module was never imported cannot have been raised."""
    roots = tuple(getattr(sys.modules[name], root) for name, root in _ROOT_ERRORS.items() if name in sys.modules)
    return isinstance(exc, (OSError, *roots))


# Libraries outside the vehicle's install (pyproject.toml), and the extra that brings each.
_EXTRAS = {"scipy": "topside", "prompt_toolkit": "topside", "gsw": "topside", "matplotlib": "plot", "dask": "scale",
           "distributed": "scale"}


def main(argv=None) -> int:
    argv = _joined_list_values(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser(_command_of(argv))
    args = _parse_topside_json(parser, argv) if argv[:1] == ["topside"] and "--json" in argv else parser.parse_args(argv)
    try:
        return args.func(args)
    except ModuleNotFoundError as exc:
        extra = _EXTRAS.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        message = f"it needs {exc.name}, which this install lacks: pip install 'virtual-ocean[{extra}]'"
        if args.command == "topside" and args.json:
            from topside.cli import topside_usage_error

            return topside_usage_error(message, True)
        print(f"vo {args.command}: error: {message}", file=sys.stderr)
        return 2
    except Exception as exc:
        # A project error is the user's to fix: one line, exit status 2. Anything else is a bug: the traceback.
        if not _is_project_error(exc):
            raise
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"vo {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
