"""Virtual Ocean (VO) files: an EOF set in NetCDF, read and written in the exact ICEX20 layout.

Layout (NetCDF-3 classic, as `eeof_itp_2013.nc`; C dimension order as netCDF4-python returns it):

=========== ===================== ========= ===============================================================
variable    dimensions            type      meaning
=========== ===================== ========= ===============================================================
depth       (dim_depth)           float32   depth grid, m, positive down, strictly increasing
baseval     (dim_depth)           float32   mean sound speed of the training set, m/s
eofs        (dim_eofs, dim_depth) float32   EOF k sampled on `depth`, dimensionless (weights carry m/s)
weights     (dim_eofs)            float32   an example weight vector stored by the original tool (unused)
num_eofs    ()                    float32   K
num_depth   ()                    float32   number of depth levels
pdf_val     (dim_kde, dim_eofs)   float32   KDE evaluation points of each EOF's training weights, m/s
pdf_freq    (dim_kde, dim_eofs)   float32   KDE density at those points, per (m/s)
=========== ===================== ========= ===============================================================

MATLAB's ``ncread`` reverses the dimension order, which is why MATLAB code sees ``eofs`` as depth x EOF.
The profile for weights w is ``c = baseval + eofs.T @ w`` on the file's depths; interpolate that, never the
EOFs (see `profile.py`).

The EOF-set id is a 32-bit number derived only from the numerical content that defines the set (depth,
baseval, eofs, pdf_val, pdf_freq, as float32 little-endian, with their shapes): the first four bytes of
their SHA-256. A renamed or re-stamped file keeps its id; any change to a value changes it. The example
`weights` vector and the attributes are not part of the id.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .errors import ProfileError, VirtualOceanFileError
from .profile import Interpolation, SoundSpeedProfile

__all__ = ["EofSet", "read_vo_file", "write_vo_file", "is_other_netcdf", "NonOrthonormalEofWarning"]

_ORTHONORMAL_TOLERANCE = 1e-3


class NonOrthonormalEofWarning(UserWarning):
    """The EOFs of a VO file are not orthonormal over its depth levels (e.g. after smoothing)."""


@dataclass(frozen=True, eq=False)
class EofSet:
    """An EOF set: the mean profile, K EOF shapes and the KDE of each EOF's training weights."""

    depth_m: np.ndarray  # (n,)
    baseval_mps: np.ndarray  # (n,)
    eofs: np.ndarray  # (k, n), EOF-major as stored
    kde_weight_mps: np.ndarray  # (k, m): KDE evaluation points per EOF
    kde_density: np.ndarray  # (k, m): density per (m/s) at those points
    example_weights: np.ndarray | None = None  # (k,) the file's `weights` variable, unused by the method
    attributes: dict = field(default_factory=dict)
    name: str = "eof-set"

    def __post_init__(self) -> None:
        for attr in ("depth_m", "baseval_mps", "eofs", "kde_weight_mps", "kde_density"):
            array = np.array(getattr(self, attr), dtype=np.float64)
            array.flags.writeable = False
            object.__setattr__(self, attr, array)
        problem = _structure_problem(self.depth_m, self.baseval_mps, self.eofs, self.kde_weight_mps, self.kde_density)
        if problem:
            raise ProfileError(f"{self.name}: {problem}")

    @property
    def num_eofs(self) -> int:
        return int(self.eofs.shape[0])

    @property
    def num_depth(self) -> int:
        return int(self.depth_m.size)

    @property
    def set_id(self) -> int:
        """32-bit EOF-set id from the numerical content (see the module docstring)."""
        digest = hashlib.sha256(b"virtual-ocean eof-set v1")
        for array in (self.depth_m, self.baseval_mps, self.eofs, self.kde_weight_mps, self.kde_density):
            canonical = np.ascontiguousarray(array, dtype="<f4")
            digest.update(np.asarray(canonical.shape, dtype="<u4").tobytes())
            digest.update(canonical.tobytes())
        return int.from_bytes(digest.digest()[:4], "big")

    def _weight_vector(self, weights) -> np.ndarray:
        w = np.zeros(self.num_eofs) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (self.num_eofs,):
            raise ProfileError(f"{self.name}: expected {self.num_eofs} weights, got shape {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ProfileError(f"{self.name}: weights must be finite, got {w.tolist()}")
        return w

    def speeds_at_levels(self, weights=None) -> np.ndarray:
        """c = baseval + eofs.T @ w on the file's depth levels (m/s). `None` means all weights zero."""
        return self.baseval_mps + self.eofs.T @ self._weight_vector(weights)

    def profile(self, weights=None, name: str | None = None) -> SoundSpeedProfile:
        """The Virtual Ocean profile for a weight vector, as nodes on the file's levels."""
        return SoundSpeedProfile(self.depth_m, self.speeds_at_levels(weights), name or self.name)

    def sound_speed(self, depth_m, weights=None, method: Interpolation = "linear") -> np.ndarray:
        """Sound speed (m/s) at any depths for a weight vector, interpolating the reconstructed profile."""
        return self.profile(weights).evaluate(depth_m, method)


def _structure_problem(depth, baseval, eofs, kde_x, kde_f) -> str | None:
    n = depth.size
    if depth.ndim != 1 or n < 2:
        return f"depth must be 1-D with at least 2 levels, got shape {depth.shape}"
    if baseval.shape != (n,):
        return f"baseval must have shape ({n},) like depth, got {baseval.shape}"
    if eofs.ndim != 2 or eofs.shape[1] != n:
        return f"eofs must have shape (num_eofs, {n}), got {eofs.shape}"
    k = eofs.shape[0]
    if kde_x.shape != kde_f.shape or kde_x.ndim != 2 or kde_x.shape[0] != k:
        return f"KDE arrays must both have shape ({k}, num_kde), got {kde_x.shape} and {kde_f.shape}"
    for name, array in (("depth", depth), ("baseval", baseval), ("eofs", eofs), ("pdf_val", kde_x), ("pdf_freq", kde_f)):
        if not np.all(np.isfinite(array)):
            return f"{name} contains NaN or infinite values at {np.argwhere(~np.isfinite(array)).tolist()[:5]}"
    if np.any(np.diff(depth) <= 0):
        i = int(np.flatnonzero(np.diff(depth) <= 0)[0])
        return f"depth is not strictly increasing at index {i + 1} ({depth[i]} m then {depth[i + 1]} m)"
    if np.any(np.diff(kde_x, axis=1) <= 0):
        return "pdf_val (KDE evaluation points) must increase for every EOF"
    if np.any(kde_f < 0):
        return "pdf_freq (KDE density) must not be negative"
    return None


def _orthonormality_error(eofs: np.ndarray) -> float:
    gram = eofs @ eofs.T
    return float(np.max(np.abs(gram - np.eye(eofs.shape[0]))))


_REQUIRED = {
    "depth": ("dim_depth",),
    "baseval": ("dim_depth",),
    "eofs": ("dim_eofs", "dim_depth"),
    "pdf_val": ("dim_kde", "dim_eofs"),
    "pdf_freq": ("dim_kde", "dim_eofs"),
}


def is_other_netcdf(path: str | Path) -> bool:
    """Whether `path` is a readable NetCDF file with none of a VO file's variables: a folder of VO files may also hold
    other NetCDF data (ICEX20's bathymetry), which is no VO file rather than a broken one."""
    import netCDF4

    try:
        with netCDF4.Dataset(path, "r") as dataset:
            return not any(name in dataset.variables for name in _REQUIRED)
    except OSError:
        return False


def read_vo_file(path: str | Path) -> EofSet:
    """Read and validate a VO file. Raises `VirtualOceanFileError` naming the file and the problem."""
    import netCDF4

    path = Path(path)
    if not path.is_file():
        raise VirtualOceanFileError(str(path), "no such file")
    try:
        dataset = netCDF4.Dataset(path, "r")
    except OSError as exc:
        raise VirtualOceanFileError(str(path), f"not a readable NetCDF file ({exc})") from None
    with dataset:
        dataset.set_auto_mask(False)
        arrays = {}
        for name, dims in _REQUIRED.items():
            if name not in dataset.variables:
                raise VirtualOceanFileError(str(path), f"missing variable {name!r}")
            variable = dataset.variables[name]
            if variable.dimensions != dims:
                raise VirtualOceanFileError(
                    str(path), f"variable {name!r} has dimensions {variable.dimensions}, expected {dims}"
                )
            arrays[name] = np.asarray(variable[:], dtype=np.float64)
        example = None
        if "weights" in dataset.variables:
            example = np.asarray(dataset.variables["weights"][:], dtype=np.float64)
        for name, expected in (("num_eofs", arrays["eofs"].shape[0]), ("num_depth", arrays["depth"].size)):
            if name in dataset.variables and int(round(float(dataset.variables[name][...]))) != expected:
                raise VirtualOceanFileError(
                    str(path), f"{name} says {float(dataset.variables[name][...]):g} but the arrays hold {expected}"
                )
        attributes = {key: dataset.getncattr(key) for key in dataset.ncattrs()}
    problem = _structure_problem(arrays["depth"], arrays["baseval"], arrays["eofs"], arrays["pdf_val"].T, arrays["pdf_freq"].T)
    if problem:
        raise VirtualOceanFileError(str(path), problem)
    if example is not None and (example.shape != (arrays["eofs"].shape[0],) or not np.all(np.isfinite(example))):
        raise VirtualOceanFileError(str(path), f"variable 'weights' must be {arrays['eofs'].shape[0]} finite values")
    error = _orthonormality_error(arrays["eofs"])
    if error > _ORTHONORMAL_TOLERANCE:
        warnings.warn(
            f"{path}: EOFs are not orthonormal over the depth levels (max |E E^T - I| = {error:.3g});"
            " least-squares fits remain valid but weights are not independent projections",
            NonOrthonormalEofWarning,
            stacklevel=2,
        )
    return EofSet(
        depth_m=arrays["depth"],
        baseval_mps=arrays["baseval"],
        eofs=arrays["eofs"],
        kde_weight_mps=arrays["pdf_val"].T,
        kde_density=arrays["pdf_freq"].T,
        example_weights=example,
        attributes=attributes,
        name=path.stem,
    )


def write_vo_file(eof_set: EofSet, path: str | Path, provenance: str = "") -> Path:
    """Write `eof_set` in the ICEX20 layout with CF-style attributes; returns the path.

    The original global attributes are kept; `history`, `Conventions` and `eof_set_id` are added.
    """
    import netCDF4

    path = Path(path)
    k, n = eof_set.eofs.shape
    m = eof_set.kde_weight_mps.shape[1]
    example = eof_set.example_weights if eof_set.example_weights is not None else np.zeros(k)
    with netCDF4.Dataset(path, "w", format="NETCDF3_CLASSIC") as dataset:
        dataset.createDimension("dim_depth", n)
        dataset.createDimension("dim_eofs", k)
        dataset.createDimension("dim_kde", m)
        specs = [
            ("depth", ("dim_depth",), eof_set.depth_m, "m", "depth below the sea surface, positive down"),
            ("weights", ("dim_eofs",), example, "m s-1", "example EOF weights stored with the set (not used)"),
            ("eofs", ("dim_eofs", "dim_depth"), eof_set.eofs, "1", "empirical orthogonal functions of sound speed"),
            ("baseval", ("dim_depth",), eof_set.baseval_mps, "m s-1", "mean sound speed of the training set"),
            ("num_eofs", (), float(k), "1", "number of EOFs"),
            ("num_depth", (), float(n), "1", "number of depth levels"),
            ("pdf_val", ("dim_kde", "dim_eofs"), eof_set.kde_weight_mps.T, "m s-1", "KDE evaluation points of EOF weights"),
            ("pdf_freq", ("dim_kde", "dim_eofs"), eof_set.kde_density.T, "s m-1", "KDE density of EOF weights"),
        ]
        for name, dims, values, units, long_name in specs:
            variable = dataset.createVariable(name, "f4", dims)
            variable.units = units
            variable.long_name = long_name
            if name == "depth":
                variable.positive = "down"
                variable.standard_name = "depth"
            variable[...] = values
        attributes = {key: value for key, value in eof_set.attributes.items() if key not in ("eof_set_id",)}
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        line = f"{stamp} written by virtual-ocean" + (f": {provenance}" if provenance else "")
        attributes["history"] = (str(attributes["history"]) + "\n" + line) if "history" in attributes else line
        attributes["Conventions"] = "CF-1.8"
        attributes["eof_set_id"] = f"0x{eof_set.set_id:08x}"
        for key, value in attributes.items():
            dataset.setncattr(key, value)
    return path
