"""`vo gvel` (one OWTT to a range) and `vo vofile` (describe a Virtual Ocean file): the acoustic core's
subcommands, registered in vocli.py's table."""

from __future__ import annotations


from . import icex20  # constants only: cheap
from .cliargs import weights as _weights


def _cmd_gvel(args) -> int:
    from dataclasses import replace

    from onboard import GroupVelocityConfig, TraceConfig, VirtualOcean

    ocean = VirtualOcean.from_file(args.vo, args.weights, args.bottom, args.interpolation)
    rays = {"num_rays": args.rays} if args.rays else {}
    # No --arrivals: the vehicle's own settings, whatever GroupVelocityConfig's default is.
    makers = {"bellhop": TraceConfig.bellhop_compatible, "exact": TraceConfig.exact,
              "exact1": TraceConfig.exact_first_order}
    trace = makers[args.arrivals](**rays) if args.arrivals else replace(GroupVelocityConfig().trace, **rays)
    config = GroupVelocityConfig(trace=trace)
    estimates = ocean.group_velocity(args.source_depth, args.receiver_depth, args.seed_range, args.owtt, config)
    print(f"EOF set 0x{ocean.set_id:08x}, profile {ocean.profile_hash}, OWTT {args.owtt:.6f} s,"
          f" seed range {args.seed_range:.2f} m")
    for name, e in estimates.items():
        flag = " (fallback: harmonic mean speed)" if e.fallback else ""
        print(f"{name}: v = {e.group_velocity_mps:.3f} +- {e.group_velocity_std_mps:.3f} m/s, bounces {e.bounces},"
              f" {e.arrival_count} arrivals, range {e.range_m:.2f} m{flag}")
    return 0


def _cmd_vofile(args) -> int:
    from onboard import read_vo_file

    eof_set = read_vo_file(args.file)
    print(f"{args.file}: EOF-set id 0x{eof_set.set_id:08x}, {eof_set.num_eofs} EOFs on {eof_set.num_depth} levels"
          f" ({eof_set.depth_m[0]:g}..{eof_set.depth_m[-1]:g} m)")
    for k in range(eof_set.num_eofs):
        x = eof_set.kde_weight_mps[k]
        print(f"  EOF {k + 1}: KDE support {x[0]:.3f}..{x[-1]:.3f} m/s")
    return 0


def _add_gvel(sub, help_text: str) -> None:
    p = sub.add_parser("gvel", help=help_text)
    p.add_argument("--vo", required=True, help="Virtual Ocean NetCDF file")
    p.add_argument("--weights", type=_weights, help="comma-separated EOF weights in m/s (default: all zero)")
    p.add_argument("--source-depth", type=float, required=True, help="m")
    p.add_argument("--receiver-depth", type=float, required=True, help="m")
    p.add_argument("--seed-range", type=float, required=True, help="extrapolated horizontal range q_hat, m")
    p.add_argument("--owtt", type=float, required=True, help="measured one-way travel time, s")
    p.add_argument("--bottom", type=float, default=icex20.BOTTOM_DEPTH_M, help="flat bottom depth, m")
    p.add_argument("--interpolation", default="spline", choices=("linear", "pchip", "spline"))
    p.add_argument("--arrivals", choices=("bellhop", "exact", "exact1"), default=None,
                   help="how arrivals are formed (as in vo replay; default: the vehicle's, GroupVelocityConfig)")
    p.add_argument("--rays", type=int, default=None, help="rays of the fan (default: 3600, or 3501 BELLHOP beams)")
    p.set_defaults(func=_cmd_gvel)


def _add_vofile(sub, help_text: str) -> None:
    p = sub.add_parser("vofile", help=help_text)
    p.add_argument("file")
    p.set_defaults(func=_cmd_vofile)


# The subcommands this package adds to `vo` (vocli.py's table names each with its help line).
COMMANDS = {"gvel": _add_gvel, "vofile": _add_vofile}
