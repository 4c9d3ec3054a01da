"""The training profiles of an EOF build, from any number of files or folders in any of the formats read here:
`open_source` picks the reader of each input (CSV, NetCDF profiles, Argo, ITP) and joins them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import InputFormatError
from .profiles import Profiles
from .argo import ArgoSource, is_argo
from .readers import CsvSource, ItpSource, NetcdfSource

__all__ = ["MultiSource", "open_source"]


@dataclass(frozen=True)
class MultiSource:
    """Several sources read as one; a chunk is (source index, that source's chunk)."""

    sources: tuple

    @property
    def description(self) -> str:
        return "; ".join(s.description for s in self.sources)

    def chunks(self, profiles_per_chunk: int) -> list:
        return [(i, c) for i, s in enumerate(self.sources) for c in s.chunks(profiles_per_chunk)]

    def read(self, chunk) -> Profiles:
        return self.sources[chunk[0]].read(chunk[1])

    def read_all(self) -> Profiles:
        return Profiles.concatenate([s.read_all() for s in self.sources])


def _netcdf_source(path: str):
    """An `ArgoSource` for an Argo profile file, else the CF `NetcdfSource` (errors of a missing file come later)."""
    if not Path(path).is_file():
        return NetcdfSource(path)
    with NetcdfSource(path)._open() as dataset:
        return ArgoSource(path) if is_argo(dataset) else NetcdfSource(path)


def open_source(paths, format: str = "auto", id_column: str | None = None):
    """A source for the given files or folders. `format` is auto (by extension), csv, netcdf or itp."""
    paths = [str(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    if not paths:
        raise InputFormatError("(no input)", "give at least one profile file or folder")
    if format not in ("auto", "csv", "netcdf", "itp"):
        raise InputFormatError(", ".join(paths), f"unknown format {format!r}; choose auto, csv, netcdf or itp")
    sources = []
    itp = []
    for path in paths:
        kind = format
        if kind == "auto":
            suffix = Path(path).suffix.lower()
            kind = {".csv": "csv", ".txt": "csv", ".nc": "netcdf", ".nc4": "netcdf", ".cdf": "netcdf", ".dat": "itp"}.get(suffix)
            if kind is None:
                kind = "itp" if Path(path).is_dir() else None
            if kind is None:
                raise InputFormatError(path, "cannot tell the format from the name; pass --format csv, netcdf or itp")
        if kind == "itp":
            itp.append(path)
        elif kind == "csv":
            sources.append(CsvSource(path, id_column))
        else:
            sources.append(_netcdf_source(path))
    if itp:
        sources.append(ItpSource.from_paths(itp))
    return sources[0] if len(sources) == 1 else MultiSource(tuple(sources))
