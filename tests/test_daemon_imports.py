"""The vehicle daemon needs no SciPy: its spline, PCHIP and chi-square quantiles are onboard's. SciPy's subpackages
cost the daemon about 60 MB of resident memory (bench/bench_daemon.py), so its import path must not load them."""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# numba imports the scipy package itself to check its version (scipy.version and private modules come with it),
# and on its first compilation or cache load numba.np.arraymath probes for BLAS with scipy.linalg.cython_blas.
NUMBAS_OWN = {"scipy.linalg"}

# An expression the child prints: its public scipy subpackages, comma-separated.
_PUBLIC_SCIPY = ("','.join(sorted(m for m in sys.modules if m.count('.') == 1 and m.startswith('scipy.')"
                 " and m[6] != '_' and m != 'scipy.version'))")

# What the daemon does up to its first range and fix, as `vo onboard` runs it (config, VO files, the ocean's medium,
# a ray table, a PCHIP profile, a least-squares fix through the chi-square quantiles).
_DAEMON_WORK = """
import math
from pathlib import Path
from onboard.daemon.app import OnboardDaemon
from onboard.daemon.config import load_config

tmp = Path.cwd()
(tmp / "vehicle.toml").write_text('base = "{config}"\\n[security]\\nauthentication = "off"\\n[paths]\\nstate_dir = "s"\\nlog_dir = "l"\\n')
config = load_config(tmp / "vehicle.toml").with_overrides(device=str(tmp / "no-modem"), state_dir=tmp / "state",
                                                  log_dir=tmp / "log", socket=tmp / "nav.sock",
                                                  status_socket=tmp / "status.sock")
daemon = OnboardDaemon(config)
try:
    estimates = daemon.ocean.group_velocity(30.0, 50.0, 1500.0, 1.04)  # a ray table, as the ranger's worker
    assert math.isfinite(estimates["nbc"].range_m), estimates
    assert daemon.ocean.profile.evaluate([10.0, 300.0], "pchip").shape == (2,)
    # One range from each of the five beacons: the third makes the least-squares fix, whose residual test takes a
    # chi-square quantile; the other two go through the filter.
    vehicle = (100.0, -200.0)
    for beacon in config.beacons:
        r = math.hypot(vehicle[0] - beacon.x_m, vehicle[1] - beacon.y_m)
        daemon.nav.update_range(1000.0, (beacon.x_m, beacon.y_m), r, 3.0, beacon_id=beacon.beacon_id)
    assert daemon.nav.initialised and daemon.nav.counters.fixes == 1, daemon.nav.counters
finally:
    daemon.close()
""".format(config=ROOT / "firmware_configs" / "vehicles" / "icex20.toml")


def _run(code: str, cwd: Path) -> str:
    completed = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True)
    assert completed.returncode == 0, completed.stderr[-3000:]
    return completed.stdout.strip()


def test_the_daemons_import_path_loads_no_scipy_subpackage(tmp_path):
    code = f"import sys, vocli\nimport onboard.daemon.app, onboard.daemon.config, onboard.daemon.jsonlog\nprint({_PUBLIC_SCIPY})"
    assert _run(code, tmp_path) == ""


def test_running_the_daemon_loads_only_the_scipy_numba_probes_for(tmp_path):
    loaded = _run(f"import sys\n{_DAEMON_WORK}\nprint({_PUBLIC_SCIPY})", tmp_path)
    assert set(loaded.split(",")) - {""} <= NUMBAS_OWN, loaded


def test_the_daemon_starts_ranges_and_fixes_with_scipy_unimportable(tmp_path):
    # sys.modules["scipy"] = None makes every `import scipy...` raise ImportError. numba tolerates that (no version
    # check, no BLAS: our kernels use none); anything of the daemon's own that needs SciPy fails here.
    _run(textwrap.dedent("""
        import sys
        sys.modules["scipy"] = None
    """) + _DAEMON_WORK, tmp_path)


def test_a_command_whose_extra_is_missing_says_which_extra_to_install(tmp_path):
    # As on a vehicle's install (no topside extra): prompt_toolkit and SciPy cannot be imported.
    script = ("import sys; sys.modules['prompt_toolkit'] = None; sys.modules['scipy'] = None; import vocli;"
              " sys.exit(vocli.main(sys.argv[1:]))")
    console = subprocess.run([sys.executable, "-c", script, "topside", "--script", "/dev/null"], cwd=ROOT,
                             capture_output=True, text=True)
    assert console.returncode == 2, console.stderr
    assert "vo topside: error: it needs prompt_toolkit" in console.stderr
    assert "pip install 'virtual-ocean[topside]'" in console.stderr and "Traceback" not in console.stderr
    warmup = subprocess.run([sys.executable, "-c", script, "warmup"], cwd=ROOT, capture_output=True, text=True)
    assert warmup.returncode == 0 and "the topside TDA's skipped" in warmup.stdout, warmup.stderr
