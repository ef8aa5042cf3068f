"""View features: a (36, D) float32 array per (scan, viewpoint).

Backends behind one interface: `InMemoryFeatureStore`, `HDF5FeatureStore` (the layout of the public
precomputed feature files: one dataset per viewpoint, key "{scan}_{viewpoint}", shape (36, D), read
lazily and checked on read) and `LazyScanFeatureStore` (computed per scan on first use: toy houses).
"""
from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections import OrderedDict
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from ..files import as_path, atomic_file
from ..errors import FeatureError, UnknownScanError
from .panorama import N_VIEWS

__all__ = ["FeatureStore", "InMemoryFeatureStore", "HDF5FeatureStore", "LazyScanFeatureStore", "write_hdf5_features",
           "feature_key", "check_feature_dim"]


def feature_key(scan: str, viewpoint: str) -> str:
    return f"{scan}_{viewpoint}"


def _check(arr: np.ndarray, dim: int | None, where: str) -> np.ndarray:
    """The (36, D) float32 array of `arr`, or FeatureError naming `where`: shape, dtype, finiteness."""
    try:
        arr = np.asarray(arr)
    except (TypeError, ValueError) as exc:
        raise FeatureError(f"{where}: features are not an array ({exc})") from None
    if arr.ndim != 2 or arr.shape[0] != N_VIEWS or arr.shape[1] < 1 or (dim is not None and arr.shape[1] != dim):
        want = f"({N_VIEWS}, {dim if dim is not None else 'D'})"
        raise FeatureError(f"{where}: features have shape {tuple(arr.shape)}, expected {want}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise FeatureError(f"{where}: features have dtype {arr.dtype}, expected a float type")
    with np.errstate(over="ignore"):
        out = arr.astype(np.float32, copy=False)
    if not np.isfinite(out).all():
        what = "NaN or inf" if not np.isfinite(arr).all() else "values beyond float32's range"
        raise FeatureError(f"{where}: features contain {what}")
    return out


def check_feature_dim(features: "FeatureStore | None", view_dim: int, who: str = "the model") -> None:
    """Raise FeatureError unless `features` give `view_dim`-dimensional view features.

    Call it where a world's features meet an agent (before a rollout or a description): otherwise a
    wrong dimension surfaces as a matrix-multiplication error deep inside F^v.
    """
    if features is None:
        raise FeatureError(f"the world has no view features, but {who} needs {view_dim}-dimensional ones")
    dim = getattr(features, "dim", None)
    if dim != view_dim:
        raise FeatureError(f"{getattr(features, 'source', 'features')}: view features have dimension {dim}, "
                           f"but {who} expects view_dim {view_dim}")


#: the HDF5 file attribute that says where its features came from ("synthetic": made up, not images)
PROVENANCE_ATTR = "lana_explain.provenance"


class FeatureStore(ABC):
    """Interface: `get(scan, viewpoint) -> (36, D) float32`, `dim`, `holds(scan, viewpoint)` (`in` with a
    (scan, viewpoint) tuple), `keys()`."""

    dim: int
    source: str = "features"
    #: where the features came from: "file" (a named feature file), "generator" (toy houses), "memory"
    #: (given in memory), each with `synthetic` True where they are made up rather than seen
    kind: str = "memory"
    synthetic: bool = False

    def provenance(self) -> dict:
        """{"kind", "source", "synthetic"}: what an explanation records of its view features."""
        return {"kind": self.kind, "source": self.source, "synthetic": bool(self.synthetic)}

    @abstractmethod
    def get(self, scan: str, viewpoint: str) -> np.ndarray:
        """The (36, D) float32 features of one viewpoint."""

    @abstractmethod
    def keys(self) -> Iterator[tuple[str, str]]:
        """Every (scan, viewpoint) the store holds."""

    def __contains__(self, key: object) -> bool:
        """Whether the store holds (scan, viewpoint); anything that is not such a pair is not held."""
        if not isinstance(key, tuple) or len(key) != 2:
            return False
        return self.holds(*key)

    @abstractmethod
    def holds(self, scan: str, viewpoint: str) -> bool:
        """Whether the store holds features for (scan, viewpoint)."""

    def _missing(self, scan: str, viewpoint: str) -> FeatureError:
        return FeatureError(f"{self.source}: no features for scan {scan} viewpoint {viewpoint} "
                            f"(key {feature_key(scan, viewpoint)!r})")


class InMemoryFeatureStore(FeatureStore):
    """Features held in a dict {(scan, viewpoint): (36, D) array}."""

    def __init__(self, features: Mapping[tuple[str, str], np.ndarray] | None = None,
                 dim: int | None = None, source: str = "in-memory features", synthetic: bool = False) -> None:
        self.source = source
        self.synthetic = bool(synthetic)
        self._data: dict[tuple[str, str], np.ndarray] = {}
        self.dim = dim  # type: ignore[assignment]
        if features is not None and not isinstance(features, Mapping):
            raise FeatureError(f"{source}: features must be a mapping (scan, viewpoint) -> (36, D) array, "
                               f"got a {type(features).__name__}")
        for key, arr in (features or {}).items():
            if not isinstance(key, tuple) or len(key) != 2:
                raise FeatureError(f"{source}: key {key!r:.60} must be a (scan, viewpoint) pair")
            scan, vp = key
            self.set(scan, vp, arr)

    def set(self, scan: str, viewpoint: str, arr: np.ndarray) -> None:
        arr = _check(arr, self.dim, f"{self.source}: scan {scan} viewpoint {viewpoint}")
        if self.dim is None:
            self.dim = arr.shape[1]
        self._data[(scan, viewpoint)] = arr

    def get(self, scan: str, viewpoint: str) -> np.ndarray:
        try:
            return self._data[(scan, viewpoint)]
        except KeyError:
            raise self._missing(scan, viewpoint) from None

    def keys(self) -> Iterator[tuple[str, str]]:
        return iter(self._data)

    def holds(self, scan: str, viewpoint: str) -> bool:
        try:
            return (scan, viewpoint) in self._data
        except TypeError:  # unhashable ids
            return False

    def __len__(self) -> int:
        return len(self._data)


class LazyScanFeatureStore(FeatureStore):
    """Features computed a scan at a time on first request and cached.

    `viewpoints(scan)` lists a scan's viewpoints, `compute(scan)` returns their (N, 36, D) features in
    that order. At most `max_cached_houses` scans are held (least recently used dropped first; None
    keeps every scan).
    """

    def __init__(self, scans: Sequence[str], viewpoints: Callable[[str], Sequence[str]],
                 compute: Callable[[str], np.ndarray], dim: int, max_cached_houses: int | None = 16,
                 source: str = "features") -> None:
        self.dim, self.source, self.max_cached_houses = int(dim), source, max_cached_houses
        self.kind = "generator"
        self._scans = list(scans)
        self._scan_set = set(self._scans)
        self._viewpoints, self._compute = viewpoints, compute
        self._cache: OrderedDict[str, dict[str, np.ndarray]] = OrderedDict()

    def house_features(self, scan: str) -> dict[str, np.ndarray]:
        """{viewpoint: (36, D)} of one scan (computed once, then cached)."""
        if scan not in self._scan_set:
            raise UnknownScanError(f"{self.source}: unknown scan {scan!r}")
        feats = self._cache.get(scan)
        if feats is None:
            feats = self._cache[scan] = dict(zip(self._viewpoints(scan), self._compute(scan)))
            while self.max_cached_houses is not None and len(self._cache) > max(1, self.max_cached_houses):
                self._cache.popitem(last=False)
        self._cache.move_to_end(scan)
        return feats

    def get(self, scan: str, viewpoint: str) -> np.ndarray:
        if scan not in self._scan_set:
            raise self._missing(scan, viewpoint)
        try:
            return self.house_features(scan)[viewpoint]
        except KeyError:
            raise self._missing(scan, viewpoint) from None

    def keys(self) -> Iterator[tuple[str, str]]:
        for scan in self._scans:
            for vp in self._viewpoints(scan):
                yield scan, vp

    def holds(self, scan: str, viewpoint: str) -> bool:
        try:
            return scan in self._scan_set and viewpoint in self._viewpoints(scan)
        except TypeError:  # unhashable ids
            return False

    def __len__(self) -> int:
        return sum(len(self._viewpoints(s)) for s in self._scans)

    def cache_all(self) -> "LazyScanFeatureStore":
        """Compute and keep every scan's features in memory (ResourceError first if they would not fit
        the memory budget of `lana_explain.resources`)."""
        from ..resources import check_fits

        check_fits(f"{self.source}: keeping the view features of all {len(self._scans)} scans",
                   len(self) * N_VIEWS * self.dim * 4, "train on fewer houses or raise the budget")
        self.max_cached_houses = None
        for s in self._scans:
            self.house_features(s)
        return self

    def clear_cache(self) -> None:
        self._cache.clear()

    @property
    def cached_scans(self) -> list[str]:
        return list(self._cache)


class HDF5FeatureStore(FeatureStore):
    """Lazy reader of an HDF5 feature file with datasets "{scan}_{viewpoint}" of shape (36, D).

    Arrays are read on first access and cached (`cache=True`) up to `max_cache_mb` (default: the memory
    budget of `lana_explain.resources`), least recently used first out; each is checked for shape and NaNs.
    """

    def __init__(self, path: str | os.PathLike, cache: bool = True, max_cache_mb: float | None = None,
                 allow_external_links: bool = False) -> None:
        import h5py

        self.allow_external_links = allow_external_links
        self.path = as_path(path, "feature file", FeatureError)
        self.source = str(self.path)
        self.kind = "file"
        if not self.path.is_file():
            raise FeatureError(f"{self.path}: feature file not found")
        try:
            self._file = h5py.File(self.path, "r")
        except OSError as exc:
            raise FeatureError(f"{self.path}: not a readable HDF5 file ({exc})") from None
        try:  # nothing half-opened: on any refusal the file is closed again
            mark = self._file.attrs.get(PROVENANCE_ATTR)
            self.synthetic = str(mark.decode() if isinstance(mark, bytes) else mark).startswith("synthetic") \
                if mark is not None else False
            self._keys = set(self._file.keys())
            if not self._keys:
                raise FeatureError(f"{self.path}: the feature file holds no datasets")
            first = self._dataset(sorted(self._keys)[0])
            if len(first.shape) != 2 or first.shape[0] != N_VIEWS or first.shape[1] < 1:
                raise FeatureError(f"{self.path}: dataset {first.name} has shape {first.shape}, "
                                   f"expected ({N_VIEWS}, D)")
            if not np.issubdtype(first.dtype, np.floating):
                raise FeatureError(f"{self.path}: dataset {first.name} has dtype {first.dtype}, expected a float type")
        except BaseException:
            self._file.close()
            raise
        self.dim = int(first.shape[1])
        self._cache: OrderedDict[str, np.ndarray] | None = OrderedDict() if cache else None
        self._cache_bytes = 0
        if max_cache_mb is None and cache:
            from ..resources import memory_budget_mb

            max_cache_mb = memory_budget_mb()
        self.max_cache_bytes = int((max_cache_mb or 0) * 2 ** 20)

    def _dataset(self, key: str):
        import h5py

        link = self._file.get(key, getlink=True)
        if isinstance(link, h5py.ExternalLink) and not self.allow_external_links:
            raise FeatureError(f"{self.path}: entry {key!r} is an external link to {link.filename}:{link.path}; "
                               "open the store with allow_external_links=True to follow it")
        try:
            obj = self._file[key]
        except (KeyError, OSError, RuntimeError) as exc:
            raise FeatureError(f"{self.path}: entry {key!r} cannot be read ({exc})") from None
        if not isinstance(obj, h5py.Dataset):
            raise FeatureError(f"{self.path}: entry {key!r} is a {type(obj).__name__}, expected a dataset "
                               f"of shape ({N_VIEWS}, D)")
        if obj.is_virtual:           # a missing source file reads as zeros (the fill value): refuse it
            for src in obj.virtual_sources():
                where = Path(src.file_name) if os.path.isabs(src.file_name) else self.path.parent / src.file_name
                if src.file_name != "." and not where.is_file():
                    raise FeatureError(f"{self.path}: dataset {key!r} is virtual and its source {src.file_name} is "
                                       "missing (it would read as zeros)")
        return obj

    def get(self, scan: str, viewpoint: str) -> np.ndarray:
        key = feature_key(scan, viewpoint)
        if self._cache is not None and key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        if key not in self._keys:
            raise self._missing(scan, viewpoint)
        dataset = self._dataset(key)
        if tuple(dataset.shape) != (N_VIEWS, self.dim):   # checked before reading: a huge dataset is never loaded
            raise FeatureError(f"{self.path}: dataset {key!r}: features have shape {tuple(dataset.shape)}, "
                               f"expected ({N_VIEWS}, {self.dim})")
        try:
            raw = dataset[()]
        except (OSError, RuntimeError, TypeError, ValueError) as exc:
            raise FeatureError(f"{self.path}: dataset {key!r} cannot be read ({exc})") from None
        arr = _check(raw, self.dim, f"{self.path}: dataset {key!r}")
        if self._cache is not None and arr.nbytes <= self.max_cache_bytes:
            self._cache[key] = arr
            self._cache_bytes += arr.nbytes
            while self._cache_bytes > self.max_cache_bytes:         # bounded: least recently used out
                self._cache_bytes -= self._cache.popitem(last=False)[1].nbytes
        return arr

    @property
    def cache_bytes(self) -> int:
        """Bytes of feature arrays held in the read cache (at most `max_cache_bytes`)."""
        return self._cache_bytes

    def keys(self) -> Iterator[tuple[str, str]]:
        for k in sorted(self._keys):
            scan, _, vp = k.partition("_")
            yield scan, vp

    def holds(self, scan: str, viewpoint: str) -> bool:
        return feature_key(scan, viewpoint) in self._keys

    def __len__(self) -> int:
        return len(self._keys)

    def close(self) -> None:
        self._file.close()


def write_hdf5_features(path: str | os.PathLike,
                        items: Iterable[tuple[str, str, np.ndarray]] | FeatureStore, synthetic: bool = False) -> Path:
    """Write (scan, viewpoint, (36, D) array) items to `path` atomically (temp file, then rename);
    `synthetic` marks the file as made-up features (an explanation on them then carries a warning)."""
    import h5py

    path = as_path(path, "feature file", FeatureError)
    if isinstance(items, FeatureStore):
        store = items
        synthetic = synthetic or store.synthetic
        items = ((s, v, store.get(s, v)) for s, v in store.keys())
    elif isinstance(items, (str, bytes, Mapping)) or not isinstance(items, Iterable):
        raise FeatureError(f"{path}: items must be (scan, viewpoint, array) triples or a FeatureStore, "
                           f"got a {type(items).__name__}")
    with atomic_file(path) as tmp:
        dim = None
        written: set[str] = set()
        with h5py.File(tmp, "w") as f:
            if synthetic:
                f.attrs[PROVENANCE_ATTR] = "synthetic"
            for k, item in enumerate(items):
                if not isinstance(item, (tuple, list)) or len(item) != 3 or \
                        not all(isinstance(x, str) and x for x in item[:2]):
                    raise FeatureError(f"{path}: item {k} must be (scan, viewpoint, array) with non-empty ids")
                scan, vp, arr = item
                for what, x in (("scan", scan), ("viewpoint", vp)):
                    if "/" in x or x in (".", "..") or any(ord(c) < 32 or c.isspace() for c in x):
                        raise FeatureError(f"{path}: item {k}: {what} {x!r} cannot be an HDF5 key its reader reads "
                                           "back (no '/', whitespace or control characters)")
                key = feature_key(scan, vp)
                if key in written:
                    raise FeatureError(f"{path}: scan {scan} viewpoint {vp} (key {key!r}) given twice")
                arr = _check(arr, dim, f"{path}: scan {scan} viewpoint {vp}")
                dim = arr.shape[1]
                f.create_dataset(key, data=arr)
                written.add(key)
    return path
