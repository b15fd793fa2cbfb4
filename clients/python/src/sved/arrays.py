"""Estimates as numpy arrays (needs the ``numpy`` extra)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from ._wire import ControlEvent, Lagged

if TYPE_CHECKING:
    import numpy.typing as npt

__all__ = ["as_arrays"]

_SCALARS = ("rho", "volume")
_VECTORS = ("centre", "semi_axes", "truth")
_MATRICES = ("p", "shape", "axes")
# Per identification shape: its scalars, its intervals [lo, hi] and its
# vectors of one entry per term.
_HTS_SCALARS = ("mass_mean", "mass_std", "alpha", "beta", "k_alpha", "k_beta")
_HTS_INTERVALS = ("mass_interval",)
_PARAMETRIC_SCALARS = ("parameter_mean", "parameter_std")
_PARAMETRIC_INTERVALS = ("parameter_interval",)
_PARAMETRIC_TERMS = ("coefficients", "half_widths")


def _numpy() -> Any:
    try:
        import numpy
    except ImportError:
        raise ImportError(
            "sved.as_arrays needs numpy: pip install 'sved-client[numpy]' (or pip install numpy)"
        ) from None
    return numpy


def _kind(ident: Any) -> str:
    # Which identification shape (leniently: by any field of its own).
    parametric = _PARAMETRIC_SCALARS + _PARAMETRIC_INTERVALS + _PARAMETRIC_TERMS
    return "parametric" if any(key in ident for key in parametric) else "hts"


def _float(v: Any) -> float:
    return float("nan") if v is None else float(v)


def as_arrays(
    estimates: Iterable[Mapping[str, Any] | Lagged | ControlEvent],
) -> dict[str, npt.NDArray[Any]]:
    """Stacks estimates into numpy arrays, one row per estimate.

    Keys (N estimates, n states, k grid points, K terms): ``t`` (N,),
    ``centre`` (N, n), ``p`` and ``shape`` (N, n, n), ``rho`` and ``volume``
    (N,), ``bounds`` (N, n, 2) (``bounds[:, i, 0]`` the lower bound of state
    i), ``semi_axes`` (N, n), ``axes`` (N, n, n), ``realizable`` and
    ``verifiable`` (N,) booleans; where the estimates have them, ``truth``
    (N, n) and the identification outputs ``probabilities`` (N, k),
    ``mmae_centre`` (N, n) and ``mmae_p`` (N, n, n), with an HTS's
    ``mass_mean``, ``mass_std``, ``alpha``, ``beta``, ``k_alpha``,
    ``k_beta`` (N,) and ``mass_interval`` (N, 2), or a parametric model's
    ``parameter_mean``, ``parameter_std`` (N,), ``parameter_interval``
    (N, 2), ``coefficients`` and ``half_widths`` (N, K); with a gate,
    ``gated`` (N,) booleans; with diagnostics, ``innovation`` (N, p),
    ``energy``, ``budget`` and ``budget_share`` (N,).

    Numbers the server gave as null (an unbounded set: ``verifiable`` false;
    a diagnostic of a sample without a measurement) are NaN.
    :class:`Lagged`, :class:`Gap` and :class:`ControlEvent` items are skipped.

    ``seq`` (N,) integers, and ``revises`` (N,) integers (0 where an
    estimate revises none) when any estimate is a revision. Estimates of a
    ``fields=`` request: only the keys of the fields they hold (NaN, or
    False, in a row whose estimate lacks a field that others have).

    Raises:
        ImportError: numpy is not installed.
    """
    np_: Any = _numpy()
    items = [e for e in estimates if not isinstance(e, (Lagged, ControlEvent))]
    n_rows = len(items)

    def dim() -> int:
        for e in items:
            for key in ("centre", "truth", "semi_axes", "bounds", "p", "shape", "axes"):
                if e.get(key) is not None:
                    return len(e[key])
            ident = e.get("identification")
            if ident:
                return len(ident["mmae_centre"])
        return 0

    n = dim()

    def vec(v: Any, size: int) -> list[float]:
        return [float("nan")] * size if v is None else [_float(x) for x in v]

    def mat(v: Any, size: int) -> list[list[float]]:
        return [[float("nan")] * size] * size if v is None else [vec(r, size) for r in v]

    def has(key: str) -> bool:
        # Every key for no estimates at all (the shapes are still right).
        return not items or any(key in e for e in items)

    out: dict[str, Any] = {}
    if any("seq" in e for e in items):
        out["seq"] = np_.array([int(e.get("seq") or 0) for e in items], dtype=np_.int64)
    if any("revises" in e for e in items):
        out["revises"] = np_.array([int(e.get("revises") or 0) for e in items], dtype=np_.int64)
    if has("t"):
        out["t"] = np_.array([_float(e.get("t")) for e in items], dtype=float)
    for key in ("realizable", "verifiable"):
        if has(key):
            out[key] = np_.array([bool(e.get(key)) for e in items], dtype=bool)
    for key in _SCALARS:
        if has(key):
            out[key] = np_.array([_float(e.get(key)) for e in items], dtype=float)
    for key in _VECTORS:
        if not (any(key in e for e in items) if key == "truth" else has(key)):
            continue
        width = n
        if key == "truth":  # one entry per state; its own width, should it differ
            width = next((len(e["truth"]) for e in items if e.get("truth") is not None), n)
        out[key] = np_.array([vec(e.get(key), width) for e in items], dtype=float).reshape(
            n_rows, width
        )
    for key in _MATRICES:
        if has(key):
            out[key] = np_.array([mat(e.get(key), n) for e in items], dtype=float).reshape(
                n_rows, n, n
            )
    nan2 = [float("nan")] * 2
    if has("bounds"):
        out["bounds"] = np_.array(
            [
                [vec(b, 2) for b in e["bounds"]] if e.get("bounds") is not None else [nan2] * n
                for e in items
            ],
            dtype=float,
        ).reshape(n_rows, n, 2)
    if any("gated" in e for e in items):
        out["gated"] = np_.array([bool(e.get("gated")) for e in items], dtype=bool)
    diags = [e.get("diagnostics") for e in items]
    if any(d is not None for d in diags):
        rows_d = [d if d is not None else {} for d in diags]
        p = max((len(d.get("innovation") or ()) for d in rows_d), default=0)
        out["innovation"] = np_.array(
            [vec(d.get("innovation"), p) for d in rows_d], dtype=float
        ).reshape(n_rows, p)
        for key in ("energy", "budget", "budget_share"):
            out[key] = np_.array([_float(d.get(key)) for d in rows_d], dtype=float)
    idents = [e.get("identification") for e in items]
    if any(i is not None for i in idents):
        present = [i for i in idents if i is not None]
        kinds = {_kind(i) for i in present}
        k = max(len(i["probabilities"]) for i in present)
        blank: dict[str, Any] = {}
        rows = [i if i is not None else blank for i in idents]
        scalars: tuple[str, ...] = _HTS_SCALARS if "hts" in kinds else ()
        intervals: tuple[str, ...] = _HTS_INTERVALS if "hts" in kinds else ()
        if "parametric" in kinds:
            scalars += _PARAMETRIC_SCALARS
            intervals += _PARAMETRIC_INTERVALS
            terms = max((len(i.get("coefficients") or ()) for i in present), default=0)
            for key in _PARAMETRIC_TERMS:
                out[key] = np_.array([vec(r.get(key), terms) for r in rows], dtype=float).reshape(
                    n_rows, terms
                )
        out["probabilities"] = np_.array(
            [vec(r.get("probabilities"), k) for r in rows], dtype=float
        ).reshape(n_rows, k)
        for key in scalars:
            out[key] = np_.array([_float(r.get(key)) for r in rows], dtype=float)
        for key in intervals:
            out[key] = np_.array([vec(r.get(key), 2) for r in rows], dtype=float).reshape(n_rows, 2)
        out["mmae_centre"] = np_.array(
            [vec(r.get("mmae_centre"), n) for r in rows], dtype=float
        ).reshape(n_rows, n)
        out["mmae_p"] = np_.array([mat(r.get("mmae_p"), n) for r in rows], dtype=float).reshape(
            n_rows, n, n
        )
    return out
