"""Dense feedforward maps: (x_r*, u_r*, r) on an (n_e, u_δ) grid, bilinearly interpolated.

Off the 12 region points (drive cycles) the switched MPC needs the feedforward at the
current θ; interpolating only the region points leaves ~7 % EGR-rate offsets, so the map is
solved on a dense grid over the validated envelope (default 21 × 21, with the region lines
added) once and cached: in memory, and on disk as ``ffmap-<key>.npz`` in the cache directory
(env ``MPCTUNE_CACHE_DIR``, default ``~/.cache/mpctune``), keyed by a hash of the parameters,
the reference map, the grid and the source code of the solver and the model it solves
(:func:`solver_digest`), so tests and workers do not recompute it and a changed solver
never reads a stale map.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from mpctune.errors import UnreachableReferenceError
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.envelope import check_theta
from mpctune.plant.ffsolve import feedforward
from mpctune.plant.parameters import FloatArray
from mpctune.plant.references import (
    ReferenceMap,
    bilinear,
    bilinear_weights,
    default_reference_map,
    dense_grid,
)

_FORMAT_VERSION = "ffmap-1"
_MEMORY: dict[str, FeedforwardTables] = {}
# Modules whose code determines the tables (solver, curve search, steady states, the
# AirPath4 model and its sub-models, bounds, nominal inputs, parameters, reference map).
_SOLVER_MODULES = (
    "ffsolve", "ffcurve", "steady", "airpath4", "turbo", "submodels", "envelope",
    "nominal", "parameters", "references",
)  # fmt: skip


def solver_digest(package_dir: Path | None = None) -> str:
    """SHA-256 of the source files the feedforward tables depend on (part of the cache key).

    ``package_dir`` defaults to this package's directory.
    """
    package_dir = Path(__file__).resolve().parent if package_dir is None else package_dir
    digest = hashlib.sha256()
    for name in _SOLVER_MODULES:
        digest.update(name.encode())
        digest.update((package_dir / f"{name}.py").read_bytes())
    return digest.hexdigest()


def cache_dir() -> Path:
    """Directory of cached derived data: ``$MPCTUNE_CACHE_DIR`` or ``~/.cache/mpctune``."""
    env = os.environ.get("MPCTUNE_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "mpctune"


@njit(cache=True)
def interpolate_kernel(
    grid_a: FloatArray, grid_b: FloatArray, table: FloatArray, a: float, b: float
) -> FloatArray:
    """Bilinear interpolation of ``table`` (m, n, k) at (a, b), clamped to the grid; (k,).

    For compiled closed loops: ``grid_a`` (m,) engine speeds [rpm], ``grid_b`` (n,) fuel
    [mg/cycle], both strictly increasing.
    """
    i, j, s, t = bilinear_weights(grid_a, grid_b, a, b)
    out: FloatArray = (1 - s) * (1 - t) * table[i, j] + s * (1 - t) * table[i + 1, j]
    out += (1 - s) * t * table[i, j + 1] + s * t * table[i + 1, j + 1]
    return out


@dataclass(frozen=True)
class FeedforwardTables:
    """Feedforward tables on a rectilinear (n_e, u_δ) grid.

    Attributes
    ----------
    n_e : ndarray, shape (m,)
        Engine speeds [rpm], increasing.
    u_delta : ndarray, shape (n,)
        Fuel levels [mg/cycle], increasing.
    x_r : ndarray, shape (m, n, 4)
        Steady states x_r* (Pa, Pa, kg/s, -).
    u_r : ndarray, shape (m, n, 3)
        Steady inputs u_r* [% open].
    r : ndarray, shape (m, n, 2)
        References (p_im [Pa], F_egr [-]).
    """

    n_e: FloatArray
    u_delta: FloatArray
    x_r: FloatArray
    u_r: FloatArray
    r: FloatArray

    def save(self, path: str | Path) -> None:
        """Write the tables as .npz (atomically, so concurrent readers never see half)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
        os.close(fd)
        with open(tmp, "wb") as fh:
            np.savez(fh, n_e=self.n_e, u_delta=self.u_delta, x_r=self.x_r, u_r=self.u_r, r=self.r)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | Path) -> FeedforwardTables:
        """Read tables written by :meth:`save`."""
        with np.load(Path(path)) as data:
            return cls(*(np.array(data[k]) for k in ("n_e", "u_delta", "x_r", "u_r", "r")))


class FeedforwardMap:
    """Dense feedforward map (x_r*, u_r*, r) over the envelope, bilinear in θ.

    ``FeedforwardMap()`` is the default map (default reference map and parameters, 21 × 21
    grid plus the region lines), taken from the memory or disk cache when there.

    Parameters
    ----------
    reference_map : ReferenceMap, optional
        Default :func:`~mpctune.plant.references.default_reference_map`.
    plant : AirPath4, optional
    n_speed, n_fuel : int
        Even grid sizes over the envelope (:func:`~mpctune.plant.references.dense_grid`).
    use_disk : bool
        Read and write the ``.npz`` cache in :func:`cache_dir`.
    tables : FeedforwardTables, optional
        Use these tables instead (nothing is computed or cached).

    Examples
    --------
    >>> x_r, u_r, r = FeedforwardMap().at([1234, 77])
    >>> u_r.round(1).tolist()
    [90.0, 40.0, 46.7]
    """

    def __init__(
        self,
        reference_map: ReferenceMap | None = None,
        *,
        plant: AirPath4 | None = None,
        n_speed: int = 21,
        n_fuel: int = 21,
        use_disk: bool = True,
        tables: FeedforwardTables | None = None,
    ) -> None:
        if tables is None:
            tables = feedforward_tables(
                reference_map, plant=plant, n_speed=n_speed, n_fuel=n_fuel, use_disk=use_disk
            )
        self.tables = tables
        self.n_e, self.u_delta = tables.n_e, tables.u_delta
        self.x_r, self.u_r, self.r = tables.x_r, tables.u_r, tables.r

    def at(self, theta: object) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(x_r (4,), u_r (3,), r (2,)) at θ = (n_e [rpm], u_δ [mg/cycle]), bilinear."""
        tv = check_theta(theta)
        i, j, s, t = bilinear_weights(self.n_e, self.u_delta, float(tv[0]), float(tv[1]))
        return (
            bilinear(self.x_r, i, j, s, t),
            bilinear(self.u_r, i, j, s, t),
            bilinear(self.r, i, j, s, t),
        )

    @property
    def table(self) -> FloatArray:
        """x_r, u_r and r stacked, shape (m, n, 9), for :func:`interpolate_kernel`."""
        return np.ascontiguousarray(np.concatenate([self.x_r, self.u_r, self.r], axis=-1))

    def save(self, path: str | Path) -> None:
        """Write the tables as .npz."""
        self.tables.save(path)

    @classmethod
    def load(cls, path: str | Path) -> FeedforwardMap:
        """A map from tables written by :meth:`save`."""
        return cls(tables=FeedforwardTables.load(path))


def _key(plant: AirPath4, ref_map: ReferenceMap, n_e: FloatArray, u_delta: FloatArray) -> str:
    digest = hashlib.sha256(_FORMAT_VERSION.encode())
    digest.update(solver_digest().encode())
    digest.update(plant.params.fingerprint().encode())
    digest.update(ref_map.fingerprint().encode())
    digest.update(n_e.tobytes() + u_delta.tobytes())
    return digest.hexdigest()[:24]


def compute_feedforward_tables(
    reference_map: ReferenceMap, n_e: FloatArray, u_delta: FloatArray, *, plant: AirPath4
) -> FeedforwardTables:
    """Solve the feedforward at every grid point (no caching; seconds to a minute).

    Raises
    ------
    UnreachableReferenceError
        The reference map asks for an unreachable reference at some grid point.
    """
    shape = (n_e.size, u_delta.size)
    x_r, u_r, r = np.empty((*shape, 4)), np.empty((*shape, 3)), np.empty((*shape, 2))
    for i, speed in enumerate(n_e):
        for j, fuel in enumerate(u_delta):
            theta = (float(speed), float(fuel))
            try:
                ff = feedforward(reference_map.at(theta), theta, plant=plant)
            except UnreachableReferenceError as exc:
                raise UnreachableReferenceError(f"feedforward map at grid point: {exc}") from exc
            x_r[i, j], u_r[i, j], r[i, j] = ff.x, ff.u, ff.y
    return FeedforwardTables(n_e.copy(), u_delta.copy(), x_r, u_r, r)


def feedforward_map(
    reference_map: ReferenceMap | None = None,
    *,
    plant: AirPath4 | None = None,
    n_speed: int = 21,
    n_fuel: int = 21,
    use_disk: bool = True,
) -> FeedforwardMap:
    """The dense feedforward map (same as :class:`FeedforwardMap` with these arguments)."""
    return FeedforwardMap(
        reference_map, plant=plant, n_speed=n_speed, n_fuel=n_fuel, use_disk=use_disk
    )


def feedforward_tables(
    reference_map: ReferenceMap | None = None,
    *,
    plant: AirPath4 | None = None,
    n_speed: int = 21,
    n_fuel: int = 21,
    use_disk: bool = True,
) -> FeedforwardTables:
    """Dense feedforward tables, from memory, the disk cache, or computed (then cached).

    Parameters
    ----------
    reference_map : ReferenceMap, optional
        Default :func:`~mpctune.plant.references.default_reference_map`.
    plant : AirPath4, optional
    n_speed, n_fuel : int
        Even grid sizes over the envelope; the region lines are added
        (:func:`~mpctune.plant.references.dense_grid`).
    use_disk : bool
        Read and write the ``.npz`` cache in :func:`cache_dir`.
    """
    plant = AirPath4() if plant is None else plant
    ref_map = default_reference_map() if reference_map is None else reference_map
    n_e, u_delta = dense_grid(n_speed, n_fuel)
    key = _key(plant, ref_map, n_e, u_delta)
    if key in _MEMORY:
        return _MEMORY[key]
    path = cache_dir() / f"ffmap-{key}.npz"
    ff_map: FeedforwardTables | None = None
    if use_disk and path.is_file():
        try:
            ff_map = FeedforwardTables.load(path)
        except (OSError, ValueError, KeyError):
            ff_map = None  # a corrupt cache file is recomputed and overwritten
    if ff_map is None:
        ff_map = compute_feedforward_tables(ref_map, n_e, u_delta, plant=plant)
        if use_disk:
            # A read-only cache directory only costs recomputation.
            with contextlib.suppress(OSError):
                ff_map.save(path)
    _MEMORY[key] = ff_map
    return ff_map
