#!/usr/bin/env python3
"""Judges an Autobahn fuzzingclient report (scripts/test-autobahn) of sved's
WebSocket endpoints; exits 1 if any case failed.

The suite is written for echo servers: most cases send messages and expect
them back. sved's endpoints speak an application protocol instead, so each
case is judged as follows.

- The suite's own verdict, when it is OK, NON-STRICT, INFORMATIONAL or
  UNIMPLEMENTED (and the closing handshake OK or INFORMATIONAL): kept.
  NON-STRICT: allowed by RFC 6455 but not the strictest reading (here: an
  invalid UTF-8 message detected at its end, not at the fragment that breaks
  it). UNIMPLEMENTED: permessage-deflate (12.*, 13.*), which the server does
  not negotiate (it is optional). INFORMATIONAL: behaviour the RFC leaves open.
- Otherwise, "answered" (stream) or "ignored" (subscribe) when the only
  difference is the echo, checked event by event:
  * stream: every message the case expects back is, at its place among the
    pongs and timeouts, one answer of the application protocol: an error
    object (`invalid_json` for a text message, `unsupported_frame` for a
    binary one: so the opcode of a reassembled message is checked too) or an
    estimate. Each message sent, fragmented or not, is answered exactly once.
  * subscribe: a consumer's messages are read and dropped; the server sends
    none back, and every other event (pongs, timeouts) is as expected.
  and the close is the one expected, or, where the case waited for an echo
  that never came, the client's own close after its timer (1001, "Going
  Away"), echoed by the server, cleanly.
- Anything else: FAILED.

Usage: autobahn-judge.py REPORT_DIR [REPORT_DIR...]
"""

import json
import re
import sys
from collections import Counter

KEPT = {"OK", "NON-STRICT", "INFORMATIONAL", "UNIMPLEMENTED"}
KEPT_CLOSE = {"OK", "INFORMATIONAL"}


def case_key(case_id):
    return [int(p) for p in case_id.split(".")]


# The report keeps the first 64 characters of a message received: enough
# for the start of an error object, which names its code first.
ERROR = re.compile(r'^\{"error":\{"code":"([a-z_]+)"')


def answer_kind(payload):
    """'text' or 'binary' for the application's answer to such a message,
    None if the payload is no answer of the protocol."""
    m = ERROR.match(payload)
    if m is None:
        # An estimate (no case sends a valid sample, so none is expected).
        return "text" if payload.startswith('{"t":') else None
    if m.group(1) == "unsupported_frame":
        return "binary"
    if m.group(1) in ("invalid_json", "invalid_sample", "payload_too_large"):
        return "text"
    return None


def normalise_expected(events, agent):
    out = []
    for e in events:
        if e[0] == "message":
            if agent == "subscribe":
                continue
            out.append(("answer", "binary" if e[2] else "text"))
        else:
            out.append(tuple(e))
    return out


def normalise_received(events, agent):
    out = []
    for e in events:
        if e[0] == "message":
            if agent == "subscribe" or e[2]:
                return None  # a subscriber gets nothing; answers are text
            kind = answer_kind(e[1])
            if kind is None:
                return None
            out.append(("answer", kind))
        else:
            out.append(tuple(e))
    return out


def client_gave_up(d):
    """The client's kill timer closed with 1001, echoed, cleanly."""
    return (
        d["behaviorClose"] == "WRONG CODE"
        and d["failedByMe"]
        and d["localCloseCode"] == 1001
        and d["remoteCloseCode"] == 1001
        and d["wasClean"]
        and ["KLE"] in d["wirelog"]
    )


def judge(d, agent):
    b, c = d["behavior"], d["behaviorClose"]
    if b in KEPT and c in KEPT_CLOSE:
        return b
    got = normalise_received(d["received"], agent)
    if got is None:
        return "FAILED"
    for key in ("OK", "NON-STRICT"):
        want = d["expected"].get(key)
        if want is not None and normalise_expected(want, agent) == got:
            break
    else:
        return "FAILED"
    if c == "OK" or client_gave_up(d):
        return "ANSWERED" if agent == "stream" else "IGNORED"
    return "FAILED"


def main(dirs):
    total = Counter()
    failed = []
    for report in dirs:
        with open(f"{report}/index.json") as f:
            index = json.load(f)
        for agent, cases in sorted(index.items()):
            counts = Counter()
            for case_id in sorted(cases, key=case_key):
                with open(f"{report}/{cases[case_id]['reportfile']}") as f:
                    d = json.load(f)
                verdict = judge(d, agent)
                counts[verdict] += 1
                if verdict == "FAILED":
                    failed.append(
                        f"{agent} {case_id}: {d['behavior']}/{d['behaviorClose']}: "
                        f"{d['result']} / {d['resultClose']} "
                        f"(server's close {d['remoteCloseCode']} {d['remoteCloseReason']!r})"
                    )
            total += counts
            summary = ", ".join(f"{n} {v}" for v, n in sorted(counts.items()))
            print(f"== {agent}: {sum(counts.values())} cases: {summary}")
    for line in failed:
        print(f"FAILED {line}")
    ok = sum(total.values()) - total["FAILED"]
    print(f"autobahn: {ok} passed, {total['FAILED']} failed")
    return 1 if failed or not total else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
