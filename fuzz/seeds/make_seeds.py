#!/usr/bin/env python3
"""Writes the seed corpora fuzz/corpus/{model,sample,step}/seed-* from the
models and samples of the project's tests and README. Run from fuzz/."""
import json, os, struct

MODELS = [
    {"kind": "hts"},
    {"kind": "hts", "identification": {}},
    {"kind": "hts", "identification": {"measurement_noise": [[4e-6, 0.0], [0.0, 1e-4]]}},
    {"kind": "hts", "mass_range": [50, 51], "r": [[1e5, 0], [0, 1e5]],
     "x0": [0.0, 0.0], "p0": [[0.01, 0], [0, 0.01]]},
    {"kind": "hts", "mass_range": [40, 100], "d": 2.0, "p0_inv": [[1.0, 0.0], [0.0, 0.1]],
     "plant": {"m1": 80, "l2": 0.5, "i2": 1.0, "g": 9.81},
     "identification": {"masses": [40, 60, 80, 100], "confidence": 2.0, "min_half_width": 1.0,
                        "process_noise": [[0.01]], "probability_floor": 1e-4},
     "integrator": {"max_step": 0.005, "step_factor": 0.1}, "t0": 1.5},
    {"kind": "linear", "a": [[0.0, 1.0], [-1.0, -0.5]], "b1": [[0.0], [1.0]],
     "c": [[1.0, 0.0]], "q": [[1.0]], "r": [[1.0]], "p0": [[1.0, 0.0], [0.0, 1.0]],
     "x0": [0.0, 0.0]},
    {"kind": "linear", "a": [[0.0]], "b1": [[1.0]], "k": [[0.5]], "c": [[1.0]],
     "q": [[1.0]], "r": [[1e4]], "p0": [[1.0]], "x0": [0.5], "d": 1.0},
    {"kind": "linear", "a": [[0.0, 0.0], [0.0, 0.0]], "b1": [[1.0], [1.0]],
     "c": [[1.0, 0.0], [0.0, 1.0]], "q": [[1.0]], "r": [[2.0, 1.0], [1.0, 4.0]],
     "p0": [[1.0, 0.0], [0.0, 1.0]], "x0": [0.0, 0.0]},
    {"kind": "linear", "a": [[-1.0, 0.5], [0.0, -2.0]], "b1": [[1.0], [0.0]],
     "b2": [[0.0], [1.0]], "k": [[1.0, 0.0]], "g": [[0.1]], "kd": [[0.0, 0.1]], "gd": [[0.2]],
     "c": [[1.0, 1.0]], "q": [[2.0]], "r": [[1.0]], "p0_inv": [[1.0, 0.0], [0.0, 1.0]],
     "x0": [1.0, -1.0], "d": 0.5},
]

SAMPLES = [
    b'{"t": 0.01, "y": [0.29, -0.1], "u": [12.5]}',
    b'{"t": 0.02, "y": [0.29, null]}',
    b'{"t": 0.03, "y": null, "u": 3}',
    b'{"t": 0}',
    b'[{"t":0.1,"y":[1,2]},{"t":0.2,"u":3}]',
    b'[]',
    b'{"t":1}\n\n{"t":2, "y": [null, 1e-3]}\n',
    b' {"t": 1e300, "y": [1e-300, -0.0], "u": [-5e-324]}',
]


def step_seed(model, samples):
    """Mode 4: u16 length, model JSON, then (flags, payload) per sample."""
    text = json.dumps(model).encode()
    return bytes([4]) + struct.pack("<H", len(text)) + text + samples


def f64(v):
    return struct.pack("<d", v)


# Samples in the step target's encoding (see fuzz_targets/step.rs).
STEP_SAMPLES = [
    # t += 1 * 10^-2 (flags bit 1 clear, a byte and an exponent byte), y both, u small.
    bytes([0b00100100, 1, 10]) + bytes([5, 12, 250, 12]) + bytes([16, 12]),
    # repeated t, y[1] missing, raw f64 values (bit 7)
    bytes([0b10010101]) + f64(0.3),
    # raw dt of 1e3, no y
    bytes([0b00000010]) + f64(1e3),
    # hostile: repeated t set to NaN
    bytes([0b01000001]) + f64(float("nan")) + bytes([0, 0]),
    # t += 200 * 10^-3, y both raw
    bytes([0b10000100, 200, 9]) + f64(0.1) + f64(-0.2),
]

os.makedirs("corpus/model", exist_ok=True)
os.makedirs("corpus/sample", exist_ok=True)
os.makedirs("corpus/step", exist_ok=True)
for i, m in enumerate(MODELS):
    open(f"corpus/model/seed-{i:02}", "wb").write(json.dumps(m).encode())
    open(f"corpus/step/seed-json-{i:02}", "wb").write(step_seed(m, b"".join(STEP_SAMPLES)))
for i, s in enumerate(SAMPLES):
    open(f"corpus/sample/seed-{i:02}", "wb").write(s)
for mode in range(4):
    # modes 0-2 canned; 3 built from the bytes that follow (an HTS, shape 0).
    head = bytes([mode]) + (bytes([0, 60, 20, 16, 12, 0, 12, 0, 12, 16, 12]) if mode == 3 else b"")
    open(f"corpus/step/seed-mode-{mode}", "wb").write(head + b"".join(STEP_SAMPLES))
