import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from onboard import ProfileError, SoundSpeedProfile, harmonic_mean_speed

Z = np.array([0.0, 20.0, 50.0, 70.0, 200.0, 1000.0])
C = np.array([1433.0, 1434.0, 1441.0, 1443.0, 1444.0, 1466.0])


@pytest.mark.parametrize("method", ["linear", "pchip", "spline"])
def test_every_interpolant_passes_through_the_nodes(method):
    profile = SoundSpeedProfile(Z, C)
    assert np.allclose(profile.evaluate(Z, method), C)


def test_spline_is_not_a_knot_and_extension_follows_the_last_gradient():
    profile = SoundSpeedProfile(Z, C)
    z = np.linspace(0, 1000, 101)
    assert np.allclose(profile.evaluate(z, "spline"), CubicSpline(Z, C, bc_type="not-a-knot")(z))
    gradient = (C[-1] - C[-2]) / (Z[-1] - Z[-2])
    assert profile.evaluate(1500.0, "spline") == pytest.approx(C[-1] + 500.0 * gradient)
    assert profile.evaluate(-5.0) == pytest.approx(C[0])


def test_uniform_grid_ends_exactly_at_the_bottom():
    grid = SoundSpeedProfile(Z, C).on_uniform_grid(2680.0, 1.0)
    assert grid.depth_m[0] == 0.0 and grid.depth_m[-1] == 2680.0 and grid.depth_m.size == 2681


@pytest.mark.parametrize(
    "depth,speed,message",
    [
        ([0.0, 10.0, 10.0], [1440.0, 1441.0, 1442.0], r"level 2: two sound speeds at 10 m \(1441 and 1442 m/s\)"),
        ([0.0, 10.0, 5.0], [1440.0, 1441.0, 1442.0], r"not strictly increasing at level 2: 10 m then 5 m"),
        ([0.0, 10.0], [1440.0, np.nan], r"sound speed is nan at 10 m \(level 1\)"),
        ([0.0, 10.0, 20.0], [1440.0, np.inf, 1441.0], r"sound speed is inf at 10 m"),
        ([0.0, 10.0, np.nan], [1440.0, 1441.0, 1442.0], r"depth is nan at level 2 \(after 10 m\)"),
        ([0.0], [1440.0], "at least 2"),
        ([5.0, 5.0], [1440.0, 1440.0], "at least 2"),  # one sample, repeated
        ([0.0, 10.0], [1440.0, -1.0], "positive, min is -1.0 m/s at 10 m"),
    ],
)
def test_bad_profiles_raise_a_clear_error(depth, speed, message):
    with pytest.raises(ProfileError, match=message):
        SoundSpeedProfile(np.array(depth), np.array(speed), "cast-x")


def test_a_sample_repeated_with_its_sound_speed_is_merged():
    profile = SoundSpeedProfile(np.array([0.0, 10.0, 10.0, 10.0, 20.0]), np.array([1440.0, 1441.0, 1441.0, 1441.0,
                                                                                  1442.0]))
    assert profile.depth_m.tolist() == [0.0, 10.0, 20.0] and profile.c_mps.tolist() == [1440.0, 1441.0, 1442.0]
    assert harmonic_mean_speed([0.0, 10.0, 10.0, 20.0], [1440.0, 1441.0, 1441.0, 1442.0], 0.0, 20.0) == \
        harmonic_mean_speed([0.0, 10.0, 20.0], [1440.0, 1441.0, 1442.0], 0.0, 20.0)


def test_harmonic_mean_is_exact_for_a_linear_profile():
    z = np.array([0.0, 100.0])
    c = np.array([1400.0, 1500.0])
    expected = 100.0 / (100.0 * np.log(1500.0 / 1400.0) / 100.0)
    assert harmonic_mean_speed(z, c, 0.0, 100.0) == pytest.approx(expected, rel=1e-12)
    assert harmonic_mean_speed(z, c, 30.0, 30.0) == pytest.approx(1430.0)


# The spline and PCHIP are onboard's own (onboard/acoustics/_cubic.py: the daemon imports no SciPy); they must give
# SciPy's numbers. On x86-64 with SciPy 1.17 they agree to the bit; 1e-12 relative leaves room for another LAPACK.
def _scipy_interpolant(method, z, c):
    from scipy.interpolate import PchipInterpolator

    return PchipInterpolator(z, c) if method == "pchip" else CubicSpline(z, c, bc_type="not-a-knot")


def _assert_like_scipy(method, z, c, zq):
    ours = SoundSpeedProfile(z, c).evaluate(zq, method)
    expected = _scipy_interpolant(method, z, c)(zq)
    assert np.max(np.abs(ours - expected) / np.maximum(np.abs(expected), 1.0)) <= 1e-12


@pytest.mark.parametrize("method", ["spline", "pchip"])
def test_interpolants_are_scipys_on_the_icex20_profiles(method, data_dir):
    from topside.replay import icex20_oceans

    for ocean in icex20_oceans(data_dir).values():
        z, c = ocean.profile.depth_m, ocean.profile.c_mps
        grid = np.arange(0.0, z[-1], 1.0)  # the tracer's 1 m grid, down to the last level
        _assert_like_scipy(method, z, c, np.concatenate([grid, z, [z[-1]]]))


@pytest.mark.parametrize("method", ["spline", "pchip"])
@pytest.mark.parametrize("levels", [2, 3, 4, 5, 8, 39])
def test_interpolants_are_scipys_on_random_profiles(method, levels):
    rng = np.random.default_rng(levels)
    for trial in range(40):
        # Spacing over five decades (the spline's elimination then swaps rows), speeds smooth, noisy or with
        # repeated values (PCHIP's flat and turning cases).
        z = np.cumsum(10.0 ** rng.uniform(-2.0, 3.0, levels))
        c = 1440.0 + np.cumsum(rng.normal(0.0, 3.0, levels))
        if trial % 3 == 1:
            c = np.round(c, 0)
        elif trial % 3 == 2:
            c = 1440.0 + rng.normal(0.0, 5.0, levels)
        zq = np.concatenate([z, rng.uniform(z[0], z[-1], 300)])
        _assert_like_scipy(method, z, c, zq)


def test_tridiagonal_solver_is_lapacks_with_row_interchanges():
    from scipy.linalg import solve_banded

    from onboard.acoustics._cubic import _solve_tridiagonal

    rng = np.random.default_rng(3)

    def entries(size):  # magnitudes 0.5..2 with random signs: about every other row needs an interchange
        return rng.uniform(0.5, 2.0, size) * rng.choice([-1.0, 1.0], size)

    for n in (2, 3, 4, 7, 30):
        for _ in range(50):
            lower, diagonal, upper, b = entries(n - 1), entries(n), entries(n - 1), entries(n)
            banded = np.zeros((3, n))
            banded[0, 1:], banded[1], banded[2, :-1] = upper, diagonal, lower
            expected = solve_banded((1, 1), banded, b)
            ours = _solve_tridiagonal(lower, diagonal, upper, b)
            assert np.max(np.abs(ours - expected)) <= 1e-10 * max(1.0, np.max(np.abs(expected)))
