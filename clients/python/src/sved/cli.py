"""The ``sved-client`` console command.

``sved-client replay MODEL SAMPLES [--url URL] [--output FILE] [--keep] [--resume]``
    creates a session with the model (a JSON file), streams the JSON-lines
    samples file over the WebSocket, writes one Estimate per line (stdout by
    default) and deletes the session unless ``--keep``. With ``--resume`` a
    lost connection (server restart) is resumed without a missing or doubled
    estimate (see :class:`sved.ResumePolicy`; ``--resume-attempts``,
    ``--resume-deadline``, ``--resume-history``).

``sved-client watch SESSION_ID [--url URL] [--count N] [--json]``
    subscribes to a session and prints, per estimate, t, centre, bounds,
    realizable and verifiable (and the identified interval of the mass, or
    of a parametric model's theta, when there is one); ``--json`` prints the
    estimates themselves. Resets and model changes of the session are
    reported on stderr.

The URL defaults to ``$SVED_URL`` or http://127.0.0.1:8080; the API key to
``$SVED_API_KEY``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, TextIO

import httpx
from websockets.exceptions import WebSocketException

from . import __version__
from ._api import DEFAULT_URL
from ._errors import SvedError
from ._resume import Resumed, ResumePolicy
from ._sync import Client
from ._wire import ControlEvent, read_samples

__all__ = ["main", "format_estimate"]


def _stdin_samples() -> Iterator[dict[str, Any]]:
    for lineno, line in enumerate(sys.stdin, 1):
        if line.strip():
            try:
                value = json.loads(line)
            except ValueError as e:
                raise ValueError(f"stdin: line {lineno}: invalid JSON: {e}") from None
            if not isinstance(value, dict):
                raise ValueError(f"stdin: line {lineno}: a sample must be a JSON object")
            yield value


def _num(v: Any) -> str:
    return "null" if v is None else f"{float(v):.6g}"


def _vec(v: Any) -> str:
    return "null" if v is None else "[" + ", ".join(_num(x) for x in v) + "]"


def format_estimate(e: Mapping[str, Any]) -> str:
    """One human-readable line for an estimate:
    ``t=... centre=[...] bounds=[[lo, hi], ...] realizable=... verifiable=...``
    (plus ``mass=[lo, hi]`` with an HTS's identification, ``theta=[lo, hi]``
    with a parametric model's)."""
    bounds = e.get("bounds")
    b = "null" if bounds is None else "[" + ", ".join(_vec(r) for r in bounds) + "]"
    line = (
        f"t={_num(e.get('t'))} centre={_vec(e.get('centre'))} bounds={b} "
        f"realizable={str(bool(e.get('realizable'))).lower()} "
        f"verifiable={str(bool(e.get('verifiable'))).lower()}"
    )
    ident = e.get("identification")
    if isinstance(ident, dict) and "mass_interval" in ident:
        line += f" mass={_vec(ident['mass_interval'])}"
    elif isinstance(ident, dict) and "parameter_interval" in ident:
        line += f" theta={_vec(ident['parameter_interval'])}"
    return line


def _replay(args: argparse.Namespace, client: Client, out: TextIO) -> int:
    with open(args.model, encoding="utf-8") as f:
        try:
            model = json.load(f)
        except ValueError as e:
            raise ValueError(f"{args.model}: invalid JSON: {e}") from None
    samples = _stdin_samples() if args.samples == "-" else read_samples(args.samples)
    resume: ResumePolicy | bool = False
    if args.resume:
        resume = ResumePolicy(
            max_attempts=args.resume_attempts,
            deadline=args.resume_deadline,
            history=args.resume_history,
            on_resume=_report_resume,
        )
    session = client.create_session(model, label=args.label)
    count = 0
    try:
        stream = session.stream(
            samples, batch=args.batch, max_in_flight=args.max_in_flight, resume=resume
        )
        for est in stream:
            out.write(json.dumps(est, separators=(",", ":")) + "\n")
            count += 1
        out.flush()
    finally:
        if args.keep:
            print(f"session {session.id} kept (token {session.token})", file=sys.stderr)
        else:
            try:
                session.delete()
            except SvedError:
                pass
    print(f"{count} estimates", file=sys.stderr)
    return 0


def _report_resume(r: Resumed) -> None:
    print(
        f"resumed at sample index {r.index} after {r.attempts} attempt(s), "
        f"{r.downtime:.2f} s: {r.recovered} estimate(s) recovered from the history, "
        f"{r.resent} sample(s) re-sent",
        file=sys.stderr,
        flush=True,
    )


def _watch(args: argparse.Namespace, client: Client, out: TextIO) -> int:
    session = client.session(args.session_id)
    shown = 0

    def lagged(n: int) -> None:
        print(f"lagged: {n} estimates missed", file=sys.stderr, flush=True)

    def event(e: ControlEvent) -> None:
        what = "reset" if e.event == "reset" else f"model changed (reset: {str(e.reset).lower()})"
        print(f"{what} at t={_num(e.t)}", file=sys.stderr, flush=True)

    with session.subscribe(lagged, on_event=event) as sub:
        if args.count is not None and args.count <= 0:
            return 0
        for est in sub:
            if args.json:
                out.write(json.dumps(est, separators=(",", ":")) + "\n")
            else:
                out.write(format_estimate(est) + "\n")
            out.flush()
            shown += 1
            if args.count is not None and shown >= args.count:
                break
    return 0


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--url",
        default=os.environ.get("SVED_URL", DEFAULT_URL),
        help="server URL (default: $SVED_URL or %(default)s)",
    )
    common.add_argument(
        "--api-key",
        default=os.environ.get("SVED_API_KEY"),
        help="operator API key, if the server requires one (default: $SVED_API_KEY)",
    )
    common.add_argument(
        "--timeout", type=float, default=30.0, help="seconds to wait for the server (default 30)"
    )
    p = argparse.ArgumentParser(
        prog="sved-client", description="Command-line client of the sved service."
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser(
        "replay",
        parents=[common],
        help="stream a samples file through a new session; write its estimates",
        description="Create a session with MODEL, stream SAMPLES (JSON lines, - for stdin) "
        "over the WebSocket, write one Estimate per line, delete the session.",
    )
    r.add_argument("model", help="model JSON file")
    r.add_argument("samples", help="samples, JSON lines (- = stdin)")
    r.add_argument("-o", "--output", default="-", help="estimates, JSON lines (default stdout)")
    r.add_argument("--keep", action="store_true", help="keep the session (prints id and token)")
    r.add_argument("--label", default=None, help="session label")
    r.add_argument("--batch", type=int, default=100, help="samples per frame (default 100)")
    r.add_argument(
        "--max-in-flight", type=int, default=4, help="unanswered frames at most (default 4)"
    )
    r.add_argument(
        "--resume",
        action="store_true",
        help="resume the stream after a lost connection (server restart): reconnect, "
        "recover lost estimates from the history, re-send the rest",
    )
    r.add_argument(
        "--resume-attempts",
        type=int,
        default=20,
        help="with --resume: connection attempts per outage (default 20)",
    )
    r.add_argument(
        "--resume-deadline",
        type=float,
        default=60.0,
        help="with --resume: seconds per outage before giving up (default 60)",
    )
    r.add_argument(
        "--resume-history",
        type=int,
        default=256,
        help="with --resume: samples in flight at most; at most the server's --history "
        "(default 256, the server's default)",
    )

    w = sub.add_parser(
        "watch",
        parents=[common],
        help="print a session's estimates as they are produced",
        description="Subscribe to SESSION_ID and print t, centre, bounds, realizable and "
        "verifiable per estimate, until the session ends.",
    )
    w.add_argument("session_id", help="session id")
    w.add_argument("-n", "--count", type=int, default=None, help="stop after this many estimates")
    w.add_argument("--json", action="store_true", help="print the estimates as JSON lines")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sved-client``; returns the exit status."""
    args = _parser().parse_args(argv)
    out: TextIO = sys.stdout
    opened: TextIO | None = None
    try:
        if getattr(args, "output", "-") != "-":
            opened = out = open(args.output, "w", encoding="utf-8")
        with Client(args.url, args.api_key, timeout=args.timeout) as client:
            if args.command == "replay":
                return _replay(args, client, out)
            return _watch(args, client, out)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except (SvedError, httpx.HTTPError, WebSocketException, OSError, ValueError) as e:
        print(f"sved-client: error: {e}", file=sys.stderr)
        return 1
    finally:
        if opened is not None:
            opened.close()


if __name__ == "__main__":
    sys.exit(main())
