"""Python client of sved, the set-valued state estimation service.

Five lines::

    import sved

    with sved.Client("http://127.0.0.1:8080") as client:
        session = client.create_session(sved.hts_model())
        for estimate in session.stream(sved.read_samples("samples.jsonl")):
            print(estimate["t"], estimate["centre"], estimate["bounds"])

Sync: :class:`Client` / :class:`Session` / :class:`Subscription`.
Asyncio: :class:`AsyncClient` / :class:`AsyncSession` / :class:`AsyncSubscription`.
Errors: :class:`ServerError` (every error body and error frame; a
``since_seq`` older than the history: :class:`HistoryGap`),
:class:`ConnectionLost` (a socket dropped mid-stream), :class:`ProtocolError`.
Resumption after a lost connection: ``session.stream(..., resume=True)``,
``session.subscribe(resume=True)`` (after the last seq delivered; what the
history lost: a :class:`Gap`), or a :class:`ResumePolicy`.
Streams: every :class:`Estimate` has its ``seq``; ``fields=`` chooses its
fields (:data:`FIELDS`), ``encoding="cbor"`` binary frames; late samples
(``create_session(model, reorder_window=s)``) revise later estimates:
:class:`Timeline` applies the revisions.
Control: ``session.reset(...)``, ``session.set_model(model)``,
``session.state()`` and ``client.import_state(exported)``,
``session.predict(t)``; subscribers see :class:`ControlEvent` items.
Models: :func:`hts_model`, :func:`linear_model`, :func:`parametric_model`
(named sensors: :func:`sensor`; the outlier gate: ``gate=``), or a ready
one from the server (``client.examples()``, ``client.example(name)``).
Diagnostics (``create_session(model, diagnostics=True)``): :func:`diagnostics_of`.
numpy: :func:`as_arrays` (optional extra ``numpy``).
"""

from __future__ import annotations

__version__ = "0.1.0"

from ._async import AsyncClient, AsyncSession, AsyncSubscription
from ._errors import ConnectionLost, HistoryGap, ProtocolError, ServerError, SvedError
from ._models import (
    PAPER_P0_INV,
    PAPER_X0,
    Gate,
    hts_model,
    linear_model,
    parametric_model,
    sensor,
)
from ._resume import Resumed, ResumePolicy
from ._sync import Client, Session, Subscription
from ._timeline import Timeline
from ._wire import (
    FIELDS,
    ControlEvent,
    Diagnostics,
    Estimate,
    Gap,
    HtsIdentification,
    Identification,
    Lagged,
    ParametricIdentification,
    Sample,
    StateExport,
    diagnostics_of,
    identification_of,
    read_samples,
)
from .arrays import as_arrays

__all__ = [
    "__version__",
    "Client",
    "Session",
    "Subscription",
    "AsyncClient",
    "AsyncSession",
    "AsyncSubscription",
    "SvedError",
    "ServerError",
    "HistoryGap",
    "ConnectionLost",
    "ProtocolError",
    "ResumePolicy",
    "Resumed",
    "Lagged",
    "Gap",
    "ControlEvent",
    "Estimate",
    "FIELDS",
    "Timeline",
    "Sample",
    "Identification",
    "HtsIdentification",
    "ParametricIdentification",
    "identification_of",
    "Diagnostics",
    "diagnostics_of",
    "StateExport",
    "hts_model",
    "linear_model",
    "parametric_model",
    "sensor",
    "Gate",
    "PAPER_P0_INV",
    "PAPER_X0",
    "read_samples",
    "as_arrays",
]
