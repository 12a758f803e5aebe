"""A run's whole final state, compared: what the resume, determinism and backend tests assert on."""

import json

import numpy as np


def final_state(checkpoint):
    """A run's final checkpoint without its wall-clock times: arrays and metadata."""
    from safetensors.numpy import load_file

    from modbench.learn.checkpoint import ARRAYS, META

    meta = json.loads((checkpoint / META).read_text())
    meta["counters"].pop("wall_s")
    for point in meta["curve"]:
        point.pop("wall_s")
    return load_file(checkpoint / ARRAYS), meta


def assert_same_state(a, b):
    (arrays_a, meta_a), (arrays_b, meta_b) = final_state(a), final_state(b)
    assert sorted(arrays_a) == sorted(arrays_b)
    for name in arrays_a:
        np.testing.assert_array_equal(arrays_a[name], arrays_b[name], err_msg=name)
    assert meta_a == meta_b
