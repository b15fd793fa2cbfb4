"""Model helpers: the Model objects of the wire format (docs/estimator.md
sections 6 and 8, forgetting section 7) as JSON-ready dicts: the HTS (:func:`hts_model`), a general
linear system (:func:`linear_model`) and a linear system whose A and B2
depend on one unknown parameter (:func:`parametric_model`); named sensors
(:func:`sensor`) and the outlier gate (``gate=``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, SupportsFloat, TypeAlias, Union

if TYPE_CHECKING:
    import numpy.typing as npt

__all__ = [
    "hts_model",
    "linear_model",
    "parametric_model",
    "sensor",
    "Gate",
    "PAPER_P0_INV",
    "PAPER_X0",
    "Matrix",
    "Vector",
    "Term",
    "TermValues",
]

#: N = P0^-1 of the paper's set-up.
PAPER_P0_INV: tuple[tuple[float, float], tuple[float, float]] = ((0.2742, 0.0), (0.0, 0.0027))
#: x0 of the paper's set-up.
PAPER_X0: tuple[float, float] = (0.3, 0.0)

#: A matrix: a sequence of rows, or a 2-D numpy array.
Matrix: TypeAlias = Union[Sequence[Sequence[float]], "npt.NDArray[Any]"]
#: A vector: a sequence of numbers, or a 1-D numpy array.
Vector: TypeAlias = Union[Sequence[float], "npt.NDArray[Any]"]
#: A term's coefficient: its values on the grid (one per point), or a
#: function of theta, evaluated by the client at each grid point.
TermValues: TypeAlias = Union[Sequence[float], "npt.NDArray[Any]", Callable[[float], SupportsFloat]]
#: One term of A(theta) or B2(theta): ``(matrix, values)``, or the wire form
#: ``{"matrix": ..., "values": ...}`` (whose values may be a function too).
Term: TypeAlias = tuple[Matrix, TermValues] | Mapping[str, Any]

#: The outlier gate of a model: S > 0, the share of the budget left
#: (d + rho before the sample) above which a measurement is not applied,
#: or the wire form ``{"budget_share": S}``.
Gate: TypeAlias = float | Mapping[str, Any]

# Matrices of an identification mapping, converted like the model's own.
_ID_MATRICES = ("process_noise", "measurement_noise")


def _rows(m: Matrix, field: str = "matrix") -> list[list[float]]:
    try:
        return [[float(v) for v in row] for row in m]
    except TypeError:
        raise TypeError(f"{field}: must be a matrix (a sequence of rows, or a 2-D array)") from None


def _vector(v: Vector, field: str) -> list[float]:
    try:
        return [float(x) for x in v]
    except TypeError:
        raise TypeError(f"{field}: must be a vector (a sequence of numbers)") from None


def _identity(n: int) -> list[list[float]]:
    return [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]


def _settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of an identification mapping, its matrices as lists of floats
    (and its ``prior``, the probabilities before the first sample, as a list)."""
    out = dict(settings)
    for key in _ID_MATRICES:
        if out.get(key) is not None:
            out[key] = _rows(out[key], f"identification.{key}")
    if out.get("prior") is not None:
        out["prior"] = _vector(out["prior"], "identification.prior")
    return out


def _forgetting(model: dict[str, Any], forgetting: float | None) -> None:
    if forgetting is not None:
        model["forgetting"] = float(forgetting)


def _gate(model: dict[str, Any], gate: Gate | None) -> None:
    if gate is None:
        return
    if isinstance(gate, Mapping):
        model["gate"] = dict(gate)
    elif isinstance(gate, bool):
        raise TypeError("gate must be a number (the budget share) or {'budget_share': S}")
    else:
        model["gate"] = {"budget_share": float(gate)}


def sensor(
    name: str, c: Matrix, r: Matrix, *, measurement_noise: Matrix | None = None
) -> dict[str, Any]:
    """A named sensor of a linear or parametric model (``sensors=[...]``).

    The model's outputs are its default sensor's (``c``, ``r``) followed by
    each named sensor's; a sample of this sensor says so,
    ``{"t": ..., "y": [...], "sensor": name}``, its ``y`` having this
    sensor's outputs only (the others are missing at that sample).

    Args:
        name: What samples call it.
        c: Its output matrix (p_s x n).
        r: Its IQC weight (p_s x p_s), positive semi-definite.
        measurement_noise: Its MMAE measurement-noise covariance (p_s x
            p_s); required when the model identifies.
    """
    out: dict[str, Any] = {"name": str(name), "c": _rows(c, "sensor.c"), "r": _rows(r, "sensor.r")}
    if measurement_noise is not None:
        out["measurement_noise"] = _rows(measurement_noise, "sensor.measurement_noise")
    return out


def _sensors(model: dict[str, Any], sensors: Sequence[Mapping[str, Any]] | None) -> None:
    if sensors is None:
        return
    out = []
    for i, spec in enumerate(sensors):
        if not isinstance(spec, Mapping) or not {"name", "c", "r"} <= spec.keys():
            raise TypeError(
                f"sensors[{i}]: a sensor is sved.sensor(name, c, r) or a mapping with name, c, r"
            )
        extra = {k: v for k, v in spec.items() if k not in ("name", "c", "r", "measurement_noise")}
        one = sensor(
            spec["name"], spec["c"], spec["r"], measurement_noise=spec.get("measurement_noise")
        )
        out.append({**one, **extra})  # unknown fields: the server names them
    model["sensors"] = out


def hts_model(
    mass_range: Sequence[float] = (50.0, 100.0),
    *,
    p0_inv: Matrix | None = None,
    p0: Matrix | None = None,
    x0: Vector = PAPER_X0,
    d: float = 1.0,
    q: Matrix | None = None,
    r: Matrix | None = None,
    plant: Mapping[str, float] | None = None,
    t0: float | None = None,
    forgetting: float | None = None,
    identification: bool | Mapping[str, Any] | None = True,
    integrator: Mapping[str, float] | None = None,
    gate: Gate | None = None,
) -> dict[str, Any]:
    """The JSON model of the Human Transport System, for
    :meth:`Client.create_session`.

    Defaults are the paper's set-up: masses in [50, 100] kg,
    ``p0_inv = diag(0.2742, 0.0027)``, ``x0 = [0.3, 0]``, ``d = 1``,
    ``Q = R = I`` and no forgetting (left to the server when not given).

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
        forgetting: lambda >= 0, 1/s: a discounted IQC, so that the
            estimator stays realizable over long runs (white noise spending
            e of the budget per second needs d of about e / lambda). Server
            default 0 (no forgetting).
        identification: ``True`` (default): online identification with the
            server's defaults; a mapping: identification with these settings
            (``masses``, ``confidence``, ``min_half_width``, ``process_noise``,
            ``measurement_noise``, ``probability_floor``, ``prior``: the
            probabilities before the first sample, one per mass, summing to
            1); ``False`` or ``None``: constant bounds over the whole mass range.
        integrator: Integrator settings ``{"max_step", "step_factor"}``.
        gate: The outlier gate, S > 0: a measurement that would spend more
            than S of the budget left (d + rho before it) is not applied;
            estimates then carry ``gated``.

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
        model["p0"] = _rows(p0, "p0")
    else:
        model["p0_inv"] = _rows(p0_inv if p0_inv is not None else PAPER_P0_INV, "p0_inv")
    model["x0"] = _vector(x0, "x0")
    model["d"] = float(d)
    if q is not None:
        model["q"] = _rows(q, "q")
    if r is not None:
        model["r"] = _rows(r, "r")
    if t0 is not None:
        model["t0"] = float(t0)
    _forgetting(model, forgetting)
    if identification is True:
        model["identification"] = {}
    elif isinstance(identification, Mapping):
        model["identification"] = _settings(identification)
    elif identification not in (False, None):
        raise TypeError("identification must be a bool, None or a mapping of settings")
    if integrator is not None:
        model["integrator"] = dict(integrator)
    _gate(model, gate)
    return model


def _system(
    a: Matrix,
    b1: Matrix,
    c: Matrix,
    *,
    q: Matrix,
    r: Matrix,
    b2: Matrix | None,
    k: Matrix | None,
    g: Matrix | None,
    kd: Matrix | None,
    gd: Matrix | None,
    p0: Matrix | None,
    p0_inv: Matrix | None,
    x0: Vector | None,
    d: float | None,
    t0: float | None,
    forgetting: float | None,
    integrator: Mapping[str, float] | None,
    sensors: Sequence[Mapping[str, Any]] | None,
    gate: Gate | None,
) -> dict[str, Any]:
    """The fields the linear and parametric kinds share (only those given)."""
    if p0 is not None and p0_inv is not None:
        raise ValueError("give either p0 or p0_inv, not both")
    out: dict[str, Any] = {"a": _rows(a, "a")}
    matrices = (
        ("b2", b2),
        ("b1", b1),
        ("k", k),
        ("g", g),
        ("c", c),
        ("q", q),
        ("r", r),
        ("kd", kd),
        ("gd", gd),
        ("p0", p0),
        ("p0_inv", p0_inv),
    )
    for name, value in matrices:
        if value is not None:
            out[name] = _rows(value, name)
    out["x0"] = _vector(x0, "x0") if x0 is not None else [0.0] * len(out["a"])
    if d is not None:
        out["d"] = float(d)
    if t0 is not None:
        out["t0"] = float(t0)
    _forgetting(out, forgetting)
    if integrator is not None:
        out["integrator"] = dict(integrator)
    _sensors(out, sensors)
    _gate(out, gate)
    return out


def linear_model(
    a: Matrix,
    b1: Matrix,
    c: Matrix,
    *,
    q: Matrix,
    r: Matrix,
    b2: Matrix | None = None,
    k: Matrix | None = None,
    g: Matrix | None = None,
    kd: Matrix | None = None,
    gd: Matrix | None = None,
    p0: Matrix | None = None,
    p0_inv: Matrix | None = None,
    x0: Vector | None = None,
    d: float | None = None,
    t0: float | None = None,
    forgetting: float | None = None,
    integrator: Mapping[str, float] | None = None,
    sensors: Sequence[Mapping[str, Any]] | None = None,
    gate: Gate | None = None,
) -> dict[str, Any]:
    """The JSON model of a general linear uncertain system (kind ``"linear"``,
    docs/estimator.md sections 1 and 6), for :meth:`Client.create_session` and
    :meth:`Client.start_simulation`.

    x' = A x + B1 w + B2 u, y = C x + v, with the IQC's uncertainty channels
    ``k``/``g`` (and ``kd``/``gd``). Matrices are sequences of rows or numpy
    arrays. Only the fields given are sent; the server checks every shape and
    names the field of any error (``ServerError`` ``invalid_model``).

    Args:
        a: A (n x n).
        b1: B1 (n x r): how the disturbance w enters.
        c: C (p x n).
        q: Q (r x r), the weight of w in the IQC.
        r: R (p x p), the weight of the measurement noise.
        b2: B2 (n x m), the known input (default: no input).
        k: K, g: G, kd: Kd, gd: Gd: the IQC's channels (server defaults).
        p0: P0, or ``p0_inv`` = P0^-1 (one of them is required).
        x0: Initial centre (default zeros).
        d: The IQC's d > 0 (server default).
        t0: Initial time (default 0).
        forgetting: lambda >= 0, 1/s: the discounted IQC (docs/estimator.md
            section 7, see :func:`hts_model`); server default 0.
        integrator: Integrator settings ``{"max_step", "step_factor"}``.
        sensors: Named sensors besides the default one (``c``, ``r``), each
            :func:`sensor` (name, C, R, measurement noise); a sample of one
            carries ``"sensor": name``.
        gate: The outlier gate, S > 0 (see :func:`hts_model`).

    Returns:
        A new dict, ready to be sent (and to be saved as a model file for
        ``sved replay``).
    """
    system = _system(
        a,
        b1,
        c,
        q=q,
        r=r,
        b2=b2,
        k=k,
        g=g,
        kd=kd,
        gd=gd,
        p0=p0,
        p0_inv=p0_inv,
        x0=x0,
        d=d,
        t0=t0,
        forgetting=forgetting,
        integrator=integrator,
        sensors=sensors,
        gate=gate,
    )
    return {"kind": "linear", **system}


def _term(term: Term, grid: list[float], field: str) -> dict[str, Any]:
    """The wire form of one term, its values evaluated on the grid if a function."""
    if isinstance(term, Mapping):
        out = dict(term)
        if "matrix" not in out or "values" not in out:
            raise ValueError(f"{field}: a term needs a matrix and values")
        matrix, values = out["matrix"], out["values"]
    else:
        try:
            matrix, values = term
        except (TypeError, ValueError):
            raise TypeError(
                f"{field}: a term is (matrix, values) or {{'matrix': ..., 'values': ...}}"
            ) from None
        out = {}
    out["matrix"] = _rows(matrix, f"{field}.matrix")
    if callable(values):
        evaluated = []
        for theta in grid:
            v = float(values(theta))
            if not math.isfinite(v):
                raise ValueError(f"{field}.values: the function gives {v} at theta = {theta}")
            evaluated.append(v)
        out["values"] = evaluated
    else:
        out["values"] = _vector(values, f"{field}.values")
    return out


def parametric_model(
    grid: Vector,
    a: Matrix,
    b1: Matrix,
    c: Matrix,
    *,
    q: Matrix,
    r: Matrix,
    a_terms: Sequence[Term] = (),
    b2: Matrix | None = None,
    b2_terms: Sequence[Term] = (),
    name: str | None = None,
    k: Matrix | None = None,
    g: Matrix | None = None,
    kd: Matrix | None = None,
    gd: Matrix | None = None,
    p0: Matrix | None = None,
    p0_inv: Matrix | None = None,
    x0: Vector | None = None,
    d: float | None = None,
    t0: float | None = None,
    forgetting: float | None = None,
    identification: Mapping[str, Any] | None = None,
    integrator: Mapping[str, float] | None = None,
    sensors: Sequence[Mapping[str, Any]] | None = None,
    gate: Gate | None = None,
) -> dict[str, Any]:
    """The JSON model of a linear system whose A and B2 depend on one
    unknown constant parameter theta (kind ``"parametric"``, docs/estimator.md
    section 8), for :meth:`Client.create_session` and
    :meth:`Client.start_simulation`.

    ``A(theta) = a + sum_k a_k(theta) A_k`` and ``B2(theta) = b2 + sum_k
    b_k(theta) B2_k``, each coefficient given on the ``grid`` of theta and
    piecewise linear between its points. A term is ``(matrix, values)``
    where ``values`` is either a sequence (one value per grid point) or a
    function of theta that the client evaluates at each grid point::

        spring, damper = 2.0, 0.4               # m x'' = u - spring x - damper x', m unknown
        sved.parametric_model(
            [0.5, 0.75, 1.0, 1.25, 1.5], name="mass",
            a=[[0, 1], [0, 0]],
            a_terms=[([[0, 0], [1, 0]], lambda m: -spring / m),
                     ([[0, 0], [0, 1]], lambda m: -damper / m)],
            b2=[[0], [0]], b2_terms=[([[0], [1]], lambda m: 1 / m)],
            b1=[[0], [1]], c=[[1, 0]], q=[[100]], r=[[10]], p0=[[0.25, 0], [0, 0.25]],
            forgetting=0.2,
            identification={"process_noise": [[1e-4]], "measurement_noise": [[1e-4]]},
        )

    The other fields are those of :func:`linear_model`. The server checks
    every shape, the grid (2 to 256 points, strictly increasing) and the
    terms, and names the field of any error (``ServerError``
    ``invalid_model``, e.g. ``model.a_terms[1].matrix: must have 2 rows``).

    Args:
        grid: theta_1 < ... < theta_N (N >= 2), the grid of the parameter.
        a: A0 (n x n), the part of A that does not depend on theta.
        b1: B1 (n x r).
        c: C (p x n).
        q: Q (r x r).
        r: R (p x p).
        a_terms: Terms of A: ``(A_k (n x n), values or function)``.
        b2: B20 (n x m), the part of B2 that does not depend on theta.
        b2_terms: Terms of B2: ``(B2_k (n x m), values or function)``.
            At least one term in all.
        name: The parameter's name (e.g. ``"mass"``), used in messages.
        k, g, kd, gd, p0, p0_inv, x0, d, t0, integrator, sensors, gate: as
            for :func:`linear_model` (``x0`` default zeros; ``p0`` or
            ``p0_inv`` required; with identification, each sensor needs its
            ``measurement_noise``).
        forgetting: lambda >= 0, 1/s: the discounted IQC (see
            :func:`hts_model`); server default 0.
        identification: Online identification of theta by a bank of Kalman
            filters on the grid, which narrows the estimator's bounds:
            ``{"process_noise": W (r x r), "measurement_noise": V (p x p),
            "confidence"?, "min_half_width"?, "probability_floor"?,
            "prior"?}`` (W and V required; ``prior``: the probabilities
            before the first sample, one per grid point, summing to 1).
            ``None`` (default): constant bounds over the whole grid.

    Returns:
        A new dict, ready to be sent (and to be saved as a model file for
        ``sved replay``).

    Raises:
        ValueError: A term's function gives a non-finite value on the grid.
        TypeError: A matrix, vector or term is not of the right form.
    """
    points = _vector(grid, "parameter.grid")
    parameter: dict[str, Any] = {}
    if name is not None:
        parameter["name"] = name
    parameter["grid"] = points
    system = _system(
        a,
        b1,
        c,
        q=q,
        r=r,
        b2=b2,
        k=k,
        g=g,
        kd=kd,
        gd=gd,
        p0=p0,
        p0_inv=p0_inv,
        x0=x0,
        d=d,
        t0=t0,
        forgetting=forgetting,
        integrator=integrator,
        sensors=sensors,
        gate=gate,
    )
    model: dict[str, Any] = {"kind": "parametric", "parameter": parameter, "a": system.pop("a")}
    if a_terms:
        model["a_terms"] = [_term(t, points, f"a_terms[{i}]") for i, t in enumerate(a_terms)]
    if "b2" in system:
        model["b2"] = system.pop("b2")
    if b2_terms:
        model["b2_terms"] = [_term(t, points, f"b2_terms[{i}]") for i, t in enumerate(b2_terms)]
    model.update(system)
    if identification is not None:
        if not isinstance(identification, Mapping):
            raise TypeError("identification must be None or a mapping of settings")
        model["identification"] = _settings(identification)
    return model
