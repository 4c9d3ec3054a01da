"""Sound speed in sea water: Mackenzie (1981), UNESCO / Chen-Millero (Wong & Zhu 1995, ITS-90), Del Grosso (1974).

All functions are vectorised over numpy arrays (scalars in, scalars out) and take SI-style oceanographic
units: temperature in deg C (ITS-90), practical salinity (PSU), depth in metres positive down, pressure in
decibar (sea pressure, i.e. zero at the surface). Results are in m/s.

Outside an equation's validity range (`VALIDITY`) the value is still computed and a `SoundSpeedRangeWarning`
is issued once per equation and variable (the vehicle daemon evaluates sound speed per OWTT and must not flood its
log); `outside_validity` gives the same findings for one set of inputs, every time, for callers that report per
cast. The field lesson (ICEX20): a hard salinity check on Mackenzie's 25-40 PSU range nearly stopped the navigation
software when Arctic surface salinities near 28 PSU appeared, although the equation is well behaved there.

UNESCO's temperature range starts at -2 degC, not at the paper's 0 degC. Chen & Millero (1977) fitted 0-40 degC,
but the equation is the standard one for polar water (the ICEX20 instruments use it under the ice), whose
temperature lies between 0 degC and the freezing point (-1.6 degC at 29 PSU, -1.9 degC at 35 PSU). There the
polynomial is a smooth extrapolation: at -1.8 degC it agrees with Del Grosso to 0.03 m/s (30-34 PSU, 0-100 dbar)
and with Mackenzie, itself fitted down to -2 degC, to 0.2 m/s. A warning for every Arctic cast would teach the
operator to ignore the warning; below -2 degC (colder than sea water freezes below 37 PSU) it still warns.

Depth <-> pressure uses Saunders (1981), "Practical conversion of pressure to depth", J. Phys. Oceanogr. 11,
573-574: z = (1 - c1) p - c2 p^2 with c1 = (5.92 + 5.25 sin^2 lat) 1e-3 and c2 = 2.21e-6 (z in m, p in dbar).
It is exact to within 0.1 % against the full EOS-80 integration down to 10000 dbar, and it inverts in
closed form.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = [
    "SoundSpeedRangeWarning",
    "VALIDITY",
    "outside_validity",
    "mackenzie",
    "unesco",
    "del_grosso",
    "depth_to_pressure",
    "pressure_to_depth",
    "EQUATIONS",
]


class SoundSpeedRangeWarning(UserWarning):
    """An input lies outside the range over which a sound speed equation was fitted."""


#: Validity per equation: (variable, low, high, unit) for temperature, salinity and the third input (depth for
#: Mackenzie, pressure for the others), in the units the function takes (Del Grosso's pressure in kg/cm^2).
VALIDITY: dict[str, tuple[tuple[str, float, float, str], ...]] = {
    "mackenzie": (("temperature", -2.0, 30.0, "degC"), ("salinity", 25.0, 40.0, "PSU"), ("depth", 0.0, 8000.0, "m")),
    # -2 degC, not the paper's 0 degC: see the module docstring.
    "unesco": (("temperature", -2.0, 40.0, "degC"), ("salinity", 0.0, 40.0, "PSU"), ("pressure", 0.0, 10000.0, "dbar")),
    "del_grosso": (("temperature", 0.0, 30.0, "degC"), ("salinity", 30.0, 40.0, "PSU"),
                   ("pressure", 0.0, 1000.0, "kg/cm^2")),
}

_warned: set[tuple[str, str]] = set()


def _outside(equation: str, name: str, values: np.ndarray, low: float, high: float, unit: str) -> str | None:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return None
    vmin, vmax = float(finite.min()), float(finite.max())
    if vmin >= low and vmax <= high:
        return None
    return f"{equation}: {name} spans {vmin:g}..{vmax:g} {unit}, outside the fitted range {low:g}..{high:g} {unit}"


def outside_validity(equation: str, temperature_c, salinity_psu, depth_or_pressure) -> tuple[str, ...]:
    """Each input of `equation` outside its validity range, as one sentence each (empty when all are inside).

    `depth_or_pressure` is what the equation takes: depth (m) for Mackenzie, sea pressure (dbar) for UNESCO and
    Del Grosso. Unlike the warning, this answers every call: a reader reports it for each cast it reads.
    """
    if equation not in VALIDITY:
        raise ValueError(f"unknown sound speed equation {equation!r}; choose one of {tuple(VALIDITY)}")
    (t, s, z), _ = _as_arrays(temperature_c, salinity_psu, depth_or_pressure)
    if equation == "del_grosso":
        z = z / 9.80665
    found = (_outside(equation, name, values, low, high, unit)
             for values, (name, low, high, unit) in zip((t, s, z), VALIDITY[equation]))
    return tuple(problem for problem in found if problem)


def _warn_outside(equation: str, t: np.ndarray, s: np.ndarray, z: np.ndarray) -> None:
    for values, (name, low, high, unit) in zip((t, s, z), VALIDITY[equation]):
        if (equation, name) in _warned:
            continue
        problem = _outside(equation, name, values, low, high, unit)
        if problem:
            _warned.add((equation, name))
            warnings.warn(f"{problem}; computing anyway (warned once)", SoundSpeedRangeWarning, stacklevel=3)


def _as_arrays(*args):
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in args))
    scalar = all(np.ndim(a) == 0 for a in args)
    return arrays, scalar


def _out(value: np.ndarray, scalar: bool):
    return float(value) if scalar else value


def mackenzie(temperature_c, salinity_psu, depth_m):
    """Mackenzie (1981) nine-term equation, J. Acoust. Soc. Am. 70, 807-812.

    Fitted for T -2..30 deg C, S 25..40 PSU, depth 0..8000 m. Check value: 1550.744 m/s at 25 deg C,
    35 PSU, 1000 m.
    """
    (t, s, d), scalar = _as_arrays(temperature_c, salinity_psu, depth_m)
    _warn_outside("mackenzie", t, s, d)
    c = (
        1448.96
        + 4.591 * t
        - 5.304e-2 * t**2
        + 2.374e-4 * t**3
        + 1.340 * (s - 35.0)
        + 1.630e-2 * d
        + 1.675e-7 * d**2
        - 1.025e-2 * t * (s - 35.0)
        - 7.139e-13 * t * d**3
    )
    return _out(c, scalar)


# Chen & Millero (1977) as refitted to ITS-90 by Wong & Zhu (1995), J. Acoust. Soc. Am. 97, 1732-1736.
# Rows are powers of pressure (bar), columns powers of temperature.
_UNESCO_CW = (
    (1402.388, 5.03830, -5.81090e-2, 3.3432e-4, -1.47797e-6, 3.1419e-9),
    (0.153563, 6.8999e-4, -8.1829e-6, 1.3632e-7, -6.1260e-10),
    (3.1260e-5, -1.7111e-6, 2.5986e-8, -2.5353e-10, 1.0415e-12),
    (-9.7729e-9, 3.8513e-10, -2.3654e-12),
)
_UNESCO_A = (
    (1.389, -1.262e-2, 7.166e-5, 2.008e-6, -3.21e-8),
    (9.4742e-5, -1.2583e-5, -6.4928e-8, 1.0515e-8, -2.0142e-10),
    (-3.9064e-7, 9.1061e-9, -1.6009e-10, 7.994e-12),
    (1.100e-10, 6.651e-12, -3.391e-13),
)
_UNESCO_B = ((-1.922e-2, -4.42e-5), (7.3637e-5, 1.7950e-7))
_UNESCO_D = ((1.727e-3,), (-7.9836e-6,))


def _poly_tp(table, t: np.ndarray, p: np.ndarray) -> np.ndarray:
    total = np.zeros_like(t)
    for power_p, row in enumerate(table):
        total = total + np.polynomial.polynomial.polyval(t, row) * p**power_p
    return total


def unesco(temperature_c, salinity_psu, pressure_dbar):
    """UNESCO / Chen-Millero equation with the Wong & Zhu (1995) ITS-90 coefficients.

    Fitted for T 0..40 deg C, S 0..40 PSU, p 0..10000 dbar (0..1000 bar); warns below -2 deg C, not 0 (polar
    water, see the module docstring). Pressure is sea pressure in dbar.
    """
    (t, s, p_dbar), scalar = _as_arrays(temperature_c, salinity_psu, pressure_dbar)
    _warn_outside("unesco", t, s, p_dbar)
    p = p_dbar / 10.0
    c = (
        _poly_tp(_UNESCO_CW, t, p)
        + _poly_tp(_UNESCO_A, t, p) * s
        + _poly_tp(_UNESCO_B, t, p) * np.abs(s) ** 1.5
        + _poly_tp(_UNESCO_D, t, p) * s**2
    )
    return _out(c, scalar)


def del_grosso(temperature_c, salinity_psu, pressure_dbar):
    """Del Grosso (1974) NRL II equation, in the ITS-90 form of Wong & Zhu (1995).

    Fitted for T 0..30 deg C, S 30..40 PSU, p 0..1000 kg/cm^2. Pressure is given in dbar and converted to
    kg/cm^2 (1 dbar = 1/9.80665 kg/cm^2).
    """
    (t, s, p_dbar), scalar = _as_arrays(temperature_c, salinity_psu, pressure_dbar)
    p = p_dbar / 9.80665
    _warn_outside("del_grosso", t, s, p)
    dct = 0.5012285e1 * t - 0.551184e-1 * t**2 + 0.221649e-3 * t**3
    dcs = 0.1329530e1 * s + 0.1288598e-3 * s**2
    dcp = 0.1560592 * p + 0.2449993e-4 * p**2 - 0.8833959e-8 * p**3
    dcstp = (
        -0.1275936e-1 * t * s
        + 0.6353509e-2 * t * p
        + 0.2656174e-7 * t**2 * p**2
        - 0.1593895e-5 * t * p**2
        + 0.5222483e-9 * t * p**3
        - 0.4383615e-6 * t**3 * p
        - 0.1616745e-8 * s**2 * p**2
        + 0.9688441e-4 * s * t**2
        + 0.4857614e-5 * s**2 * t * p
        - 0.3406824e-3 * s * t * p
    )
    return _out(1402.392 + dct + dcs + dcp + dcstp, scalar)


def _saunders_c1(latitude_deg: float) -> float:
    return (5.92 + 5.25 * np.sin(np.radians(latitude_deg)) ** 2) * 1e-3


_SAUNDERS_C2 = 2.21e-6


def pressure_to_depth(pressure_dbar, latitude_deg: float = 45.0):
    """Depth (m, positive down) from sea pressure (dbar), Saunders (1981)."""
    (p,), scalar = _as_arrays(pressure_dbar)
    c1 = _saunders_c1(latitude_deg)
    return _out((1.0 - c1) * p - _SAUNDERS_C2 * p**2, scalar)


def depth_to_pressure(depth_m, latitude_deg: float = 45.0):
    """Sea pressure (dbar) from depth (m, positive down): the closed-form inverse of Saunders (1981)."""
    (z,), scalar = _as_arrays(depth_m)
    c1 = _saunders_c1(latitude_deg)
    a = 1.0 - c1
    # The stable root of c2 p^2 - a p + z = 0 (avoids cancellation near the surface).
    p = 2.0 * z / (a + np.sqrt(a * a - 4.0 * _SAUNDERS_C2 * z))
    return _out(p, scalar)


def _unesco_from_depth(temperature_c, salinity_psu, depth_m, latitude_deg=45.0):
    return unesco(temperature_c, salinity_psu, depth_to_pressure(depth_m, latitude_deg))


def _del_grosso_from_depth(temperature_c, salinity_psu, depth_m, latitude_deg=45.0):
    return del_grosso(temperature_c, salinity_psu, depth_to_pressure(depth_m, latitude_deg))


def _mackenzie_from_depth(temperature_c, salinity_psu, depth_m, latitude_deg=45.0):
    return mackenzie(temperature_c, salinity_psu, depth_m)


#: Equations by name, all with the signature (temperature_c, salinity_psu, depth_m, latitude_deg=45).
EQUATIONS = {
    "mackenzie": _mackenzie_from_depth,
    "unesco": _unesco_from_depth,
    "del_grosso": _del_grosso_from_depth,
}
