#!/usr/bin/env python3
"""Simulate the Human Transport System locally and stream it to sved.

The plant is the nonlinear HTS (17)-(18) of ESTIMATOR.md section 5,
integrated by RK4 at 1 ms; the controller samples every T = 10 ms, holds u,
and applies state feedback on the noisy measurement, u = -Kfb (y - r) with
Kfb = [-3000, -600] and reference r = [0.03 sin(2 pi 0.3 t), 0]. Each sample
``{"t", "y", "u"}`` is streamed to a new estimator session over the producer
WebSocket as it is simulated (back-pressure keeps the simulation just ahead
of the server); the final estimate is printed next to the true state.

    python examples/simulate_and_stream.py --url http://127.0.0.1:8080 --mass 75
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import sved


@dataclass(frozen=True)
class Plant:
    """HTS constants (defaults of ESTIMATOR.md section 5) and the rider mass."""

    m2: float = 75.0
    m1: float = 80.0
    l2: float = 0.9
    i2: float = 10.0
    g: float = 9.81

    def acceleration(self, theta: float, rate: float, u: float) -> float:
        """theta'' of (17), with m(M2, theta) of (18)."""
        lc = self.m2 * self.l2 * math.cos(theta)
        m = lc - (self.m2 + self.m1) * (self.m2 * self.l2**2 + self.i2) / lc
        return (
            u
            - (self.m2 + self.m1) * self.g * math.tan(theta)
            + self.m2 * self.l2 * math.sin(theta) * rate**2
        ) / m

    def rk4(self, x: tuple[float, float], u: float, h: float) -> tuple[float, float]:
        """One classical RK4 step with u held."""

        def f(s: tuple[float, float]) -> tuple[float, float]:
            return s[1], self.acceleration(s[0], s[1], u)

        k1 = f(x)
        k2 = f((x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]))
        k3 = f((x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]))
        k4 = f((x[0] + h * k3[0], x[1] + h * k3[1]))
        return (
            x[0] + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            x[1] + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
        )


def simulate(
    plant: Plant,
    duration: float,
    seed: int,
    period: float = 0.01,
    step: float = 0.001,
    noise: tuple[float, float] = (0.002, 0.01),
    gain: tuple[float, float] = (-3000.0, -600.0),
    truth: list[tuple[float, float]] | None = None,
) -> Iterator[dict[str, Any]]:
    """Samples of the closed loop, one per period, lazily.

    Starts upright at rest with u = 0; sample j is at t = j T and carries the
    measurement y_j = x(t_j) + v_j and the control applied from t_j on. The
    true states are appended to ``truth`` when given.
    """
    rng = random.Random(seed)
    x = (0.0, 0.0)
    u = 0.0
    substeps = round(period / step)
    for j in range(1, int(duration / period + 1e-9) + 1):
        for _ in range(substeps):
            x = plant.rk4(x, u, period / substeps)
        if not abs(x[0]) < 1.4:
            raise RuntimeError(f"the vehicle fell over at t = {j * period:.2f} s")
        t = j * period
        y = [x[0] + noise[0] * rng.gauss(0, 1), x[1] + noise[1] * rng.gauss(0, 1)]
        r = 0.03 * math.sin(2 * math.pi * 0.3 * t)
        u = -(gain[0] * (y[0] - r) + gain[1] * y[1])
        if truth is not None:
            truth.append(x)
        yield {"t": t, "y": y, "u": [u]}


def main(argv: list[str] | None = None) -> int:
    """Runs the example; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--url", default="http://127.0.0.1:8080", help="sved server")
    p.add_argument("--api-key", default=None, help="operator API key, if required")
    p.add_argument("--mass", type=float, default=75.0, help="true rider mass M2, kg")
    p.add_argument("--duration", type=float, default=20.0, help="simulated time, s")
    p.add_argument("--seed", type=int, default=1, help="noise seed")
    p.add_argument("--m1", type=float, default=80.0, help="vehicle mass M1, kg")
    p.add_argument("--l2", type=float, default=0.9, help="rider's centre of mass height L2, m")
    p.add_argument("--i2", type=float, default=10.0, help="rider's inertia I2, kg m^2")
    p.add_argument("--g", type=float, default=9.81, help="gravity, m/s^2")
    p.add_argument("--no-identification", action="store_true", help="constant bounds")
    p.add_argument("--batch", type=int, default=10, help="samples per WebSocket frame")
    p.add_argument("--keep", action="store_true", help="keep the session at the end")
    args = p.parse_args(argv)

    plant = Plant(args.mass, args.m1, args.l2, args.i2, args.g)
    model = sved.hts_model(
        plant={"m1": args.m1, "l2": args.l2, "i2": args.i2, "g": args.g},
        identification=not args.no_identification,
    )
    truth: list[tuple[float, float]] = []
    with sved.Client(args.url, args.api_key) as client:
        session = client.create_session(model, label=f"example: HTS {args.mass:g} kg")
        print(f"session {session.id}: streaming {args.duration:g} s of a {args.mass:g} kg rider")
        last: dict[str, Any] | None = None
        try:
            stream = session.stream(
                simulate(plant, args.duration, args.seed, truth=truth), batch=args.batch
            )
            for n, last in enumerate(stream, 1):
                if n % 500 == 0:
                    print(f"  t = {last['t']:.2f} s")
        finally:
            if not args.keep:
                session.delete()
    if last is None:
        print("no sample was simulated", file=sys.stderr)
        return 1
    x = truth[-1]
    print(f"final estimate at t = {last['t']:.2f} s:")
    print(f"  centre      {last['centre']}")
    print(f"  true state  {list(x)}")
    print(f"  bounds      {last['bounds']}")
    print(f"  realizable  {last['realizable']}, verifiable {last['verifiable']}")
    ident = last.get("identification")
    if ident:
        lo, hi = ident["mass_interval"]
        print(
            f"  rider mass  {ident['mass_mean']:.1f} +- {ident['mass_std']:.1f} kg "
            f"(interval [{lo:.1f}, {hi:.1f}]; true {args.mass:g})"
        )
    inside = last["bounds"] is not None and all(
        lo <= xi <= hi for xi, (lo, hi) in zip(x, last["bounds"], strict=True)
    )
    print(f"  true state within the bounds: {inside}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
