"""Step 1 of a bench upload (docs/bench-protocol.md, "Uploading a result"): parse it.

:func:`parse_upload` reads the body by its content type (JSON, CSV or MATLAB v5:
:data:`CONTENT_TYPES`) into one :class:`MeasuredSeries` in SI units, refusing anything
malformed with an :class:`~mpctune.errors.InvalidInputError` that names the field: unknown or
missing signals and units, values that are not finite numbers, signals of different lengths,
a time that is short, not increasing, uneven or too coarse (:func:`check_time`), values
implausible after unit conversion.  :mod:`mpctune.refine.measured` takes the series on
(resampling, denoising, features).
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.io
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError

FloatArray = NDArray[np.float64]

#: Longest bench sample time accepted [s].
MAX_SAMPLE_TIME_S = 0.1
#: Largest deviation of one sample interval from the median one (fraction of it).
SAMPLE_TIME_TOLERANCE = 0.01
#: Plausible intake manifold pressure after unit conversion [Pa].
P_IM_RANGE = (0.5e5, 5.0e5)
#: Plausible EGR rate after unit conversion [-].
EGR_RATE_RANGE = (-0.2, 1.0)
#: Plausible actuator commands [% open] (a little slack around 0 … 100).
INPUT_RANGE = (-5.0, 105.0)
#: Upload signal names of the inputs, in the column order of ``u`` (u_thr, u_egr, u_vgt).
INPUT_SIGNALS = ("u_th", "u_egr", "u_vgt")
CONTENT_TYPES = ("application/json", "text/csv", "application/x-matlab-data")

_PRESSURE_UNITS = {"pa": 1.0, "kpa": 1.0e3, "bar": 1.0e5}
_EGR_UNITS = {"1": 1.0, "%": 0.01}
_INPUT_UNITS = {"%": 1.0}
_ALIASES = {"u_thr": "u_th"}
_OUTPUT_SIGNALS = ("p_im", "egr_rate")
_Check = tuple[float, float, str]  # plausible range (lo, hi) and its unit


@dataclass(frozen=True, eq=False)
class MeasuredSeries:
    """A bench log in SI units, as uploaded (not yet resampled).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times relative to the step [s], strictly increasing, evenly spaced.
    p_im : ndarray, shape (n,)
        Intake manifold pressure [Pa].
    egr_rate : ndarray, shape (n,)
        EGR rate [-] (a fraction).
    u : ndarray, shape (n, 3) or None
        Actuator commands (u_thr, u_egr, u_vgt) [% open], the columns of
        :data:`mpctune.features.INPUTS`; ``None`` when the bench did not log them.
    bench : str or None
        The bench's name.
    noise_std : dict or None
        Declared sensor noise per signal, converted like the signal (p_im [Pa], egr_rate [-]).
    """

    t: FloatArray
    p_im: FloatArray
    egr_rate: FloatArray
    u: FloatArray | None = None
    bench: str | None = None
    noise_std: dict[str, float] | None = None

    @property
    def sample_time(self) -> float:
        """Median sample interval [s]."""
        return float(np.median(np.diff(self.t)))


# --- units and validation ---------------------------------------------------------------


def _factor(name: str, unit: object, table: Mapping[str, float]) -> float:
    key = str(unit).strip().lower() if unit is not None else ""
    if key not in table:
        raise InvalidInputError(
            f"{name}: unknown unit {unit!r}; expected one of {', '.join(_unit_names(table))}"
        )
    return table[key]


def _unit_names(table: Mapping[str, float]) -> list[str]:
    names = {"pa": "Pa", "kpa": "kPa", "bar": "bar"}
    return [names.get(k, k) for k in table]


def _plausible(
    name: str, raw: FloatArray, unit: str, table: Mapping[str, float], check: _Check
) -> FloatArray:
    """``raw`` converted from ``unit`` to SI, refused when outside ``check``'s range."""
    values = raw * _factor(name, unit, table)
    lo, hi, si = check
    if np.all((values >= lo) & (values <= hi)):
        return values
    fits = [u for u, f in zip(_unit_names(table), table.values(), strict=True)
            if np.all((raw * f >= lo) & (raw * f <= hi))]  # fmt: skip
    hint = f"; they look like {fits[0]}, not {unit}" if fits else ""
    raise InvalidInputError(
        f"{name}: values {np.min(raw):.4g} … {np.max(raw):.4g} {unit} are implausible "
        f"(expected {lo:g} … {hi:g} {si} after conversion){hint}"
    )


def _vector(name: str, values: object) -> FloatArray:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: not a list of numbers") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise InvalidInputError(f"{name}: must be a vector, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise InvalidInputError(f"{name}: non-finite value at sample {int(bad[0])}")
    return arr


def check_time(t: FloatArray, name: str = "t") -> None:
    """Refuse a time vector that is short, not strictly increasing, uneven or too coarse.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s].
    name : str
        The field named in the error.

    Raises
    ------
    InvalidInputError
        Fewer than 2 samples; a non-positive interval; an interval more than
        :data:`SAMPLE_TIME_TOLERANCE` from the median one; a sample time above
        :data:`MAX_SAMPLE_TIME_S`.
    """
    if t.size < 2:
        raise InvalidInputError(f"the log has fewer than 2 samples ({t.size})")
    dt = np.diff(t)
    if not np.all(dt > 0.0):
        k = int(np.flatnonzero(dt <= 0.0)[0])
        raise InvalidInputError(
            f"{name}: time not strictly increasing at sample {k + 1} ({t[k]:g} → {t[k + 1]:g} s)"
        )
    step = float(np.median(dt))
    if np.max(np.abs(dt - step)) > SAMPLE_TIME_TOLERANCE * step:
        raise InvalidInputError(
            f"{name}: uneven sample time ({np.min(dt):g} … {np.max(dt):g} s); it must be "
            f"constant within {100 * SAMPLE_TIME_TOLERANCE:g} %"
        )
    if step > MAX_SAMPLE_TIME_S * (1.0 + 1e-9):
        raise InvalidInputError(
            f"{name}: sample time {step:g} s exceeds the maximum {MAX_SAMPLE_TIME_S:g} s"
        )


def _canonical(signals: Mapping[str, object]) -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in signals.items():
        name = _ALIASES.get(str(key), str(key))
        if name in out:
            raise InvalidInputError(f"{name}: given twice")
        out[name] = value
    return out


def build_series(
    t: object,
    signals: Mapping[str, object],
    units: Mapping[str, object],
    *,
    bench: str | None = None,
    noise_std: Mapping[str, object] | None = None,
    time_field: str = "t",
) -> MeasuredSeries:
    """Validate and convert one log (shared by the parsers).

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times relative to the step [s].
    signals : mapping
        ``p_im``, ``egr_rate`` and optionally all of ``u_th`` (or ``u_thr``), ``u_egr``,
        ``u_vgt``, each shape (n,), in ``units``.
    units : mapping
        Unit per signal: p_im ``Pa``/``kPa``/``bar``, egr_rate ``1``/``%``, inputs ``%``
        (default ``%``).
    bench : str, optional
    noise_std : mapping, optional
        Declared noise per signal, in the signal's unit.
    time_field : str
        The field named in errors about the time.

    Raises
    ------
    InvalidInputError
        Anything malformed (module docstring); the message names the field.
    """
    sig, unit = _canonical(signals), _canonical(units)
    unknown = sorted(set(sig) - {*_OUTPUT_SIGNALS, *INPUT_SIGNALS})
    if unknown:
        raise InvalidInputError(f"unknown signals {unknown}")
    for name in _OUTPUT_SIGNALS:
        if name not in sig:
            raise InvalidInputError(f"{name}: signal missing")
        if unit.get(name) in (None, ""):
            raise InvalidInputError(f"{name}: unit missing")
    given = [n for n in INPUT_SIGNALS if n in sig]
    if given and len(given) < len(INPUT_SIGNALS):
        missing = [n for n in INPUT_SIGNALS if n not in sig]
        raise InvalidInputError(f"inputs {missing} missing: give all of {INPUT_SIGNALS} or none")
    arrays = {name: _vector(name, sig[name]) for name in (*_OUTPUT_SIGNALS, *given)}
    tt = _vector(time_field, t)
    lengths = {name: a.size for name, a in arrays.items()} | {time_field: tt.size}
    if len(set(lengths.values())) > 1:
        raise InvalidInputError(f"signals of different lengths: {lengths}")
    check_time(tt, time_field)
    tables: dict[str, tuple[Mapping[str, float], _Check]] = {
        "p_im": (_PRESSURE_UNITS, (*P_IM_RANGE, "Pa")),
        "egr_rate": (_EGR_UNITS, (*EGR_RATE_RANGE, "(fraction)")),
    }
    tables |= {n: (_INPUT_UNITS, (*INPUT_RANGE, "%")) for n in INPUT_SIGNALS}
    si = {
        name: _plausible(name, a, str(unit.get(name) or "%"), *tables[name])
        for name, a in arrays.items()
    }
    u = np.column_stack([si[n] for n in INPUT_SIGNALS]) if given else None
    noise = None
    if noise_std is not None:
        noise = {}
        for key, value in _canonical(noise_std).items():
            if key not in tables:
                raise InvalidInputError(f"noise_std: unknown signal {key!r}")
            level = _vector(f"noise_std.{key}", value)
            if level.size != 1 or level[0] < 0.0:
                raise InvalidInputError(f"noise_std.{key}: must be one number >= 0")
            noise[key] = float(level[0]) * _factor(key, unit.get(key) or "%", tables[key][0])
    return MeasuredSeries(tt, si["p_im"], si["egr_rate"], u, bench, noise)


# --- parsers ----------------------------------------------------------------------------


def _mapping(name: str, value: object) -> Mapping[str, object]:
    if not isinstance(value, Mapping):
        raise InvalidInputError(f"{name}: must be an object")
    return value


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise InvalidInputError(f"{name}: must be a finite number, got {value!r}")
    return float(value)


def parse_json(body: Mapping[str, Any]) -> MeasuredSeries:
    """Parse the JSON upload body of docs/bench-protocol.md.

    Parameters
    ----------
    body : mapping
        ``sample_time_s``, ``t0_s`` (default 0), ``signals``, ``units``, optionally
        ``noise_std`` and ``bench``.

    Examples
    --------
    >>> s = parse_json({"sample_time_s": 0.01, "t0_s": -0.01,
    ...                 "signals": {"p_im": [130.0, 130.2, 129.9], "egr_rate": [9.0, 9.1, 9.2]},
    ...                 "units": {"p_im": "kPa", "egr_rate": "%"}})
    >>> s.t.round(3).tolist(), s.p_im[0], round(float(s.egr_rate[2]), 3)
    ([-0.01, 0.0, 0.01], np.float64(130000.0), 0.092)
    """
    body = _mapping("body", body)
    for key in ("sample_time_s", "signals", "units"):
        if key not in body:
            raise InvalidInputError(f"{key}: missing")
    dt = _number("sample_time_s", body["sample_time_s"])
    if dt <= 0.0:
        raise InvalidInputError(f"sample_time_s: must be > 0, got {dt:g}")
    t0 = _number("t0_s", body.get("t0_s", 0.0))
    signals = _mapping("signals", body["signals"])
    p_im = signals.get("p_im")
    n = 0 if p_im is None else _vector("p_im", p_im).size
    bench = body.get("bench")
    noise = body.get("noise_std")
    return build_series(
        t0 + dt * np.arange(n),
        signals,
        _mapping("units", body["units"]),
        bench=None if bench is None else str(bench),
        noise_std=None if noise is None else _mapping("noise_std", noise),
        time_field="sample_time_s",
    )


_HEADER = re.compile(r"^\s*([A-Za-z_]\w*)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")


def _header(cells: list[str]) -> tuple[list[str], dict[str, str]]:
    names, units = [], {}
    for cell in cells:
        match = _HEADER.match(cell)
        if match is None:
            raise InvalidInputError(f"CSV header: cannot read column {cell!r} (write 'p_im [kPa]')")
        names.append(match.group(1))
        if match.group(2) is not None:
            units[match.group(1)] = match.group(2)
    if not names or names[0] != "t":
        raise InvalidInputError("CSV header: the first column must be the time 't [s]'")
    if units.get("t", "s") != "s":
        raise InvalidInputError(f"t: unit must be s, got {units['t']!r}")
    return names, units


def parse_csv(text: str) -> MeasuredSeries:
    """Parse a CSV log: header ``t [s],p_im [kPa],egr_rate [%][,u_egr [%],u_vgt [%],u_th [%]]``.

    Examples
    --------
    >>> s = parse_csv("t [s],p_im [bar],egr_rate [1]\\n0.0,1.3,0.09\\n0.01,1.31,0.091\\n")
    >>> s.p_im.tolist(), s.u is None
    ([130000.0, 131000.0], True)
    """
    rows = [r for r in csv.reader(io.StringIO(text)) if any(c.strip() for c in r)]
    if not rows:
        raise InvalidInputError("CSV: empty")
    names, units = _header(rows[0])
    if len(set(names)) != len(names):
        raise InvalidInputError(f"CSV header: duplicate columns in {names}")
    values = np.empty((len(rows) - 1, len(names)))
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(names):
            raise InvalidInputError(f"CSV row {i}: {len(row)} values for {len(names)} columns")
        for j, cell in enumerate(row):
            try:
                values[i - 2, j] = float(cell)
            except ValueError:
                raise InvalidInputError(f"{names[j]}: row {i}: {cell!r} is not a number") from None
    signals = {name: values[:, j] for j, name in enumerate(names) if j > 0}
    return build_series(values[:, 0], signals, units)


def _mat_string(data: Mapping[str, Any], key: str) -> str:
    value = data.get(key)
    arr = np.asarray(value)
    if value is None or arr.dtype.kind != "U" or arr.size != 1:
        raise InvalidInputError(f"{key}: missing or not a string")
    return str(arr.item()).strip()


_MAT_ERRORS = (
    ValueError,
    TypeError,
    IndexError,
    KeyError,
    OSError,
    EOFError,
    NotImplementedError,  # v7.3 (HDF5) files
    scipy.io.matlab.MatReadError,
)


def parse_mat(data: bytes) -> MeasuredSeries:
    """Parse a MATLAB v5 ``.mat`` log: vectors ``t``, ``p_im``, ``egr_rate`` (optionally
    ``u_egr``, ``u_vgt``, ``u_th``), strings ``p_im_unit``, ``egr_rate_unit``."""
    try:
        mat = scipy.io.loadmat(io.BytesIO(data), squeeze_me=True, chars_as_strings=True)
    except _MAT_ERRORS as exc:  # scipy's reader fails on garbage in several ways
        raise InvalidInputError(f"not a readable MATLAB v5 .mat file: {exc!r}") from exc
    if "t" not in mat:
        raise InvalidInputError("t: missing")
    keys = (*_OUTPUT_SIGNALS, *INPUT_SIGNALS, *_ALIASES)
    signals = {k: mat[k] for k in keys if k in mat}
    units = {k: _mat_string(mat, f"{k}_unit") for k in _OUTPUT_SIGNALS}
    return build_series(mat["t"], signals, units)


def parse_upload(content_type: str, body: bytes) -> MeasuredSeries:
    """Parse an upload by its content type (:data:`CONTENT_TYPES`; parameters ignored).

    Raises
    ------
    InvalidInputError
        An unsupported content type, undecodable text or a malformed log.
    """
    media = content_type.split(";", 1)[0].strip().lower()
    if media == "application/x-matlab-data":
        return parse_mat(body)
    if media not in ("application/json", "text/csv"):
        raise InvalidInputError(
            f"unsupported content type {content_type!r}; expected one of {', '.join(CONTENT_TYPES)}"
        )
    try:
        text = body.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidInputError(f"{media} body is not UTF-8: {exc}") from exc
    if media == "text/csv":
        return parse_csv(text)
    try:
        parsed = json.loads(text)
    except ValueError as exc:
        raise InvalidInputError(f"malformed JSON: {exc}") from exc
    return parse_json(_mapping("body", parsed))
