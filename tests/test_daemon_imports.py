"""The vehicle daemon runs without SciPy: importing it costs about 60 MB of the daemon's resident memory
(bench/bench_daemon.py), and the daemon needs none of it (its spline, PCHIP and chi-square quantiles are onboard's)."""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_daemon_starts_ranges_and_fixes_with_scipy_unimportable(tmp_path):
    # sys.modules["scipy"] = None makes every `import scipy...` raise ImportError. numba tolerates that (it only
    # checks SciPy's version when SciPy is there); anything of the daemon's that needs SciPy fails here.
    code = textwrap.dedent(f"""
        import math, sys
        sys.modules["scipy"] = None
        from pathlib import Path
        from onboard.daemon.app import OnboardDaemon
        from onboard.daemon.config import load_config

        tmp = Path(r"{tmp_path}")
        config = load_config(r"{ROOT / 'firmware_configs' / 'vehicles' / 'icex20.toml'}").with_overrides(
            device=str(tmp / "no-modem"), state_dir=tmp / "state", log_dir=tmp / "log", socket=tmp / "nav.sock",
            status_socket=tmp / "status.sock")
        daemon = OnboardDaemon(config)  # VO files, the not-a-knot medium, the recorder, the sockets
        try:
            estimates = daemon.ocean.group_velocity(30.0, 50.0, 1500.0, 1.04)  # a ray table, as the ranger's worker
            assert math.isfinite(estimates["nbc"].range_m), estimates
            assert daemon.ocean.profile.evaluate([10.0, 300.0], "pchip").shape == (2,)
            # One range from each of the five beacons: the third makes the least-squares fix, whose residual test
            # takes a chi-square quantile; the other two go through the filter.
            vehicle = (100.0, -200.0)
            for beacon in config.beacons:
                r = math.hypot(vehicle[0] - beacon.x_m, vehicle[1] - beacon.y_m)
                daemon.nav.update_range(1000.0, (beacon.x_m, beacon.y_m), r, 3.0, beacon_id=beacon.beacon_id)
            assert daemon.nav.initialised and daemon.nav.counters.fixes == 1, daemon.nav.counters
        finally:
            daemon.close()
        loaded = sorted(m for m in sys.modules if m.split(".")[0] == "scipy" and sys.modules[m] is not None)
        assert not loaded, loaded
    """)
    completed = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert completed.returncode == 0, completed.stderr[-3000:]
