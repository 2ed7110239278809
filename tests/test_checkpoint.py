"""tinyrl.checkpoint writes arrays into the .npz from their own memory (no 16 MB tobytes() chunks);
the bytes must be exactly those NumPy's own writer produces, for every kind of array a run saves."""

import io

import numpy as np

from tinyrl.checkpoint import _write_npz


def numpy_npz(payload: dict) -> bytes:
    """The same zip (fixed timestamps), every member written by np.lib.format.write_array."""
    f = io.BytesIO()
    _write_npz(f, payload, write_array=lambda member, a: np.lib.format.write_array(member, a, allow_pickle=False))
    return f.getvalue()


def test_npz_bytes_equal_numpys_for_every_kind_of_array():
    rng = np.random.default_rng(0)
    buffer = np.zeros((5000, 24), np.float32)
    buffer[:3000] = rng.standard_normal((3000, 24))
    payload = {
        "replay_obs": buffer[:3000],                                  # the filled part of a buffer: a view
        "weights": rng.standard_normal((24, 256)).astype(np.float32),
        "fortran": np.asfortranarray(rng.standard_normal((3, 4))),    # not C-contiguous: NumPy's own path
        "strided": np.arange(20.0)[::3],
        "scalar": np.array(0.5), "count": np.array(7), "flags": np.ones((2, 3), bool),
        "empty": np.zeros((0, 4), np.float32), "__meta__": np.array('{"step": 10, "note": "é"}'),
    }
    ours = io.BytesIO()
    _write_npz(ours, payload)
    assert ours.getvalue() == numpy_npz(payload)
    with np.load(io.BytesIO(ours.getvalue())) as f:
        for k, v in payload.items():
            np.testing.assert_array_equal(f[k], v)
