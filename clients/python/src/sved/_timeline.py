"""Revisions applied: :class:`Timeline`, the latest estimate of each sample."""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Iterator, Mapping
from typing import Any, overload

from ._wire import Estimate, estimate

__all__ = ["Timeline"]


class Timeline:
    """The estimates of a session with its revisions applied: per sample,
    its latest estimate, in time order.

    A session with a ``reorder_window`` puts a late sample in its place:
    the estimates of the samples after it are then revised, each revised
    estimate (a new seq) carrying ``revises``, the seq of the estimate it
    replaces. Feed a timeline every item of a subscription (or the
    estimates of :meth:`Session.history`): an estimate that revises one it
    holds takes its place; any other is a sample's estimate, placed by its
    ``t`` (after those of the same ``t``; in arrival order when estimates
    carry no ``t``). Items that are not estimates (:class:`Lagged`,
    :class:`Gap`, :class:`ControlEvent`) are ignored. Estimates read with
    ``fields=`` need ``seq`` and ``revises`` among them (a subscription
    always adds both).

    ``list(timeline)`` then holds one estimate per sample, in time order:
    the estimates the session would have given had every sample come in
    time (but their ``seq`` and ``revises``)::

        timeline = sved.Timeline()
        for item in session.subscribe(resume=True):
            timeline.add(item)

    Attributes:
        revised: Estimates replaced by a revision so far.
        unmatched: Revisions of an estimate the timeline never held (it
            started later, or missed it: a :class:`Gap`), kept as a sample's
            estimate.
    """

    def __init__(self, items: Iterable[Any] = ()) -> None:
        self._keys: list[tuple[float, int]] = []  # (t, arrival), sorted
        self._by_key: dict[tuple[float, int], Estimate] = {}
        self._key_of_seq: dict[int, tuple[float, int]] = {}
        self._arrivals = 0
        self.revised = 0
        self.unmatched = 0
        self.extend(items)

    def add(self, item: Any) -> Estimate | None:
        """Takes one item (an estimate; anything else is ignored). Returns
        the estimate it replaced, or ``None`` (a new sample's, or not an
        estimate)."""
        if not isinstance(item, Mapping) or "event" in item:
            return None
        e = estimate(item if isinstance(item, dict) else dict(item))
        seq, revises = e.seq, e.revises
        if revises is not None:
            key = self._key_of_seq.pop(revises, None)
            if key is not None:
                old = self._by_key[key]
                self._by_key[key] = e
                if seq is not None:
                    self._key_of_seq[seq] = key
                self.revised += 1
                return old
            self.unmatched += 1
        t = e.t
        if isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t):
            at = float(t)
        else:  # no time: after the last
            at = self._keys[-1][0] if self._keys else -math.inf
        key = (at, self._arrivals)
        self._arrivals += 1
        if not self._keys or key > self._keys[-1]:
            self._keys.append(key)
        else:
            bisect.insort(self._keys, key)
        self._by_key[key] = e
        if seq is not None:
            self._key_of_seq[seq] = key
        return None

    def extend(self, items: Iterable[Any]) -> None:
        """Takes every item, in order."""
        for item in items:
            self.add(item)

    def get(self, seq: int) -> Estimate | None:
        """The estimate whose seq is ``seq``, if it is held (not revised since)."""
        key = self._key_of_seq.get(seq)
        return None if key is None else self._by_key[key]

    def estimates(self) -> list[Estimate]:
        """One estimate per sample, in time order."""
        return [self._by_key[k] for k in self._keys]

    @property
    def latest(self) -> Estimate | None:
        """The estimate of the latest sample, if any."""
        return self._by_key[self._keys[-1]] if self._keys else None

    def __len__(self) -> int:
        return len(self._keys)

    def __iter__(self) -> Iterator[Estimate]:
        return iter(self.estimates())

    def __contains__(self, seq: object) -> bool:
        return seq in self._key_of_seq

    @overload
    def __getitem__(self, index: int) -> Estimate: ...

    @overload
    def __getitem__(self, index: slice) -> list[Estimate]: ...

    def __getitem__(self, index: int | slice) -> Estimate | list[Estimate]:
        if isinstance(index, slice):
            return [self._by_key[k] for k in self._keys[index]]
        return self._by_key[self._keys[index]]

    def __repr__(self) -> str:
        return f"Timeline({len(self)} samples, {self.revised} revised)"
