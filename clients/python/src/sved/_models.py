"""Model helpers: the HTS model as JSON (ESTIMATOR.md section 6)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["hts_model", "PAPER_P0_INV", "PAPER_X0"]

#: N = P0^-1 of the paper's set-up.
PAPER_P0_INV: tuple[tuple[float, float], tuple[float, float]] = ((0.2742, 0.0), (0.0, 0.0027))
#: x0 of the paper's set-up.
PAPER_X0: tuple[float, float] = (0.3, 0.0)

Matrix = Sequence[Sequence[float]]


def _rows(m: Matrix) -> list[list[float]]:
    return [list(map(float, row)) for row in m]


def hts_model(
    mass_range: Sequence[float] = (50.0, 100.0),
    *,
    p0_inv: Matrix | None = None,
    p0: Matrix | None = None,
    x0: Sequence[float] = PAPER_X0,
    d: float = 1.0,
    q: Matrix | None = None,
    r: Matrix | None = None,
    plant: Mapping[str, float] | None = None,
    t0: float | None = None,
    identification: bool | Mapping[str, Any] | None = True,
    integrator: Mapping[str, float] | None = None,
) -> dict[str, Any]:
    """The JSON model of the Human Transport System, for
    :meth:`Client.create_session`.

    Defaults are the paper's set-up: masses in [50, 100] kg,
    ``p0_inv = diag(0.2742, 0.0027)``, ``x0 = [0.3, 0]``, ``d = 1``,
    ``Q = R = I`` (left to the server when not given).

    Args:
        mass_range: Admissible rider masses ``[lo, hi]``, kg.
        p0_inv: N = P0^-1 (default the paper's, unless ``p0`` is given).
        p0: P0 itself, instead of ``p0_inv``.
        x0: Initial centre.
        d: The IQC's d > 0.
        q: Q (1 x 1), default identity.
        r: R (2 x 2), default identity.
        plant: Plant constants ``{"m1", "l2", "i2", "g"}`` (any subset).
        t0: Initial time (default 0).
        identification: ``True`` (default): online identification with the
            server's defaults; a mapping: identification with these settings
            (``masses``, ``confidence``, ``min_half_width``, ``process_noise``,
            ``measurement_noise``, ``probability_floor``); ``False`` or
            ``None``: constant bounds over the whole mass range.
        integrator: Integrator settings ``{"max_step", "step_factor"}``.

    Returns:
        A new dict, ready to be sent (and to be saved as a model file for
        ``sved replay``).
    """
    if p0 is not None and p0_inv is not None:
        raise ValueError("give either p0 or p0_inv, not both")
    lo, hi = mass_range
    model: dict[str, Any] = {"kind": "hts", "mass_range": [float(lo), float(hi)]}
    if plant is not None:
        model["plant"] = dict(plant)
    if p0 is not None:
        model["p0"] = _rows(p0)
    else:
        model["p0_inv"] = _rows(p0_inv if p0_inv is not None else PAPER_P0_INV)
    model["x0"] = [float(v) for v in x0]
    model["d"] = float(d)
    if q is not None:
        model["q"] = _rows(q)
    if r is not None:
        model["r"] = _rows(r)
    if t0 is not None:
        model["t0"] = float(t0)
    if identification is True:
        model["identification"] = {}
    elif isinstance(identification, Mapping):
        model["identification"] = dict(identification)
    elif identification not in (False, None):
        raise TypeError("identification must be a bool, None or a mapping of settings")
    if integrator is not None:
        model["integrator"] = dict(integrator)
    return model
