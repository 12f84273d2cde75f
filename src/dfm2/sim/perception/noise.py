"""NumPy's float32 Gaussian draws, faster: the simulated encoder's per-frame feature
noise, bit for bit.

``np.random.default_rng(seed).standard_normal(shape, dtype=np.float32)`` calls the
bit generator through a function pointer for every 32-bit word and the ziggurat
sampler for every number; on a camera frame's (cells × 384) noise that is most of
what the simulated encoder costs. :func:`add_standard_normal_f32` draws the same
numbers from the same words: the PCG64 words come from NumPy in bulk
(``BitGenerator.random_raw``), the ziggurat — NumPy's ``random_standard_normal_f``
with its tables, in numba's translation — runs compiled over them, and the scaled
noise is added to the features in the same pass. Same words in the same order (low
half of each 64-bit output first, as NumPy's ``next_uint32`` buffers them), same
float32 arithmetic: the result is NumPy's to the last bit
(``tests/sim/perception/test_sim_perception_noise.py`` checks it over millions of
draws, the rare tail and rejection branches included).
"""

from __future__ import annotations

import sys

import numba
import numpy as np
from numba.np.random._constants import (
    fi_float,
    ki_float,
    wi_float,
    ziggurat_nor_inv_r_f,
    ziggurat_nor_r_f,
)
from numpy.typing import NDArray

_F32 = np.float32
_WORDS_PER_DRAW = 1.05  # 32-bit words a draw takes on average (≈ 1.02), with margin


@numba.njit(cache=True, nogil=True, inline="always")
def _uniform(words: NDArray[np.uint32], j: int) -> np.float32:
    """NumPy's ``next_float`` of word ``j``: its top 24 bits / 2**24."""
    return _F32(_F32(words[j] >> np.uint32(8)) * _F32(1.0) / _F32(16777216.0))


@numba.njit(cache=True, nogil=True)
def _unlikely(words: NDArray[np.uint32], j: int) -> tuple[int, np.float32, bool]:
    """The ≈ 0.7 % of draws whose word ``words[j]`` falls outside its ziggurat box:
    the tail (box 0) or the rejection test, which take more words. Returns (the word
    after the draw, the draw, accepted); the word is -1 when the words run out."""
    r = words[j]
    j += 1
    idx = r & np.uint32(0xFF)
    rabs = (r >> np.uint32(9)) & np.uint32(0x0007FFFFF)
    x = _F32(_F32(rabs) * wi_float[idx])
    if (r >> np.uint32(8)) & np.uint32(1):
        x = -x
    n_words = words.shape[0]
    if idx == 0:
        while j + 2 <= n_words:
            xx = _F32(-ziggurat_nor_inv_r_f * np.log1p(_F32(-_uniform(words, j))))
            yy = _F32(-np.log1p(_F32(-_uniform(words, j + 1))))
            j += 2
            if _F32(yy + yy) > _F32(xx * xx):
                x = _F32(ziggurat_nor_r_f + xx)
                return j, -x if (rabs >> np.uint32(8)) & np.uint32(1) else x, True
        return -1, x, False
    if j + 1 > n_words:
        return -1, x, False
    y = _F32(_F32(fi_float[idx - 1] - fi_float[idx]) * _uniform(words, j) + fi_float[idx])
    # NumPy's C compares in double here: exp(-0.5 * x * x) with x promoted
    return j + 1, x, np.float64(y) < np.exp(-0.5 * np.float64(x) * np.float64(x))


@numba.njit(cache=True, nogil=True)
def _likely(
    words: NDArray[np.uint32], scale: np.float32
) -> tuple[NDArray[np.float32], NDArray[np.int64]]:
    """Every word read as the start of a draw (vectorised): its scaled draw if it falls
    inside its ziggurat box (the likely case), and the words that do not."""
    n = words.shape[0]
    scaled = np.empty(n, np.float32)
    outside = np.empty(n, np.bool_)
    for j in range(n):
        r = words[j]
        idx = r & np.uint32(0xFF)
        rabs = (r >> np.uint32(9)) & np.uint32(0x0007FFFFF)
        x = _F32(_F32(rabs) * wi_float[idx])
        if (r >> np.uint32(8)) & np.uint32(1):
            x = -x
        scaled[j] = _F32(x * scale)
        outside[j] = rabs >= ki_float[idx]
    return scaled, np.flatnonzero(outside)


@numba.njit(cache=True, nogil=True)
def _add_normals(
    flat: NDArray[np.float32], scale: np.float32, words: NDArray[np.uint32], i: int
) -> tuple[int, int]:
    """``flat[i:] += scale * z`` for NumPy's float32 ziggurat draws ``z`` from the 32-bit
    words, in stream order, while they last. Returns (next index of ``flat``, next word).

    The draws that take one word each (99.3 %) are computed for every word at once;
    between two words that start an unlikely draw they are the stream's draws in order,
    so they are added a run at a time, and only the unlikely draws are walked."""
    n, n_words = flat.shape[0], words.shape[0]
    scaled, outside = _likely(words, scale)
    j, p = 0, 0
    while i < n and j < n_words:
        while p < outside.shape[0] and outside[p] < j:  # words an unlikely draw used up
            p += 1
        stop = outside[p] if p < outside.shape[0] else n_words
        run = min(stop - j, n - i)
        for k in range(run):
            flat[i + k] = flat[i + k] + scaled[j + k]
        i += run
        j += run
        if i == n or j == n_words:
            break
        after, x, accepted = _unlikely(words, j)
        if after < 0:  # out of words mid-draw: redo it with more
            break
        j = after
        if accepted:
            flat[i] = flat[i] + _F32(x * scale)
            i += 1
    return i, j


def add_standard_normal_f32(
    out: NDArray[np.float32], scale: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """``out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(scale)``
    in place, to the last bit (module docstring). ``out``: a C-contiguous float32
    array; ``rng``: a fresh PCG64 generator (nothing drawn from it yet), used up: what
    it draws next is not what NumPy's sampler would have left it at."""
    if out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out: a C-contiguous float32 array, got {out.dtype}")
    bitgen = rng.bit_generator
    if not isinstance(bitgen, np.random.PCG64) or bitgen.state["has_uint32"]:
        raise ValueError("rng: a fresh PCG64 generator (NumPy's default_rng), nothing drawn")
    flat = out.reshape(-1)
    n, i = flat.shape[0], 0
    words = np.zeros(0, np.uint32)
    while i < n:
        fresh = bitgen.random_raw(int(_WORDS_PER_DRAW * (n - i) / 2) + 8)
        # a 64-bit output gives its low half first (NumPy's next_uint32)
        words = np.concatenate([words, _halves(fresh)])
        i, j = _add_normals(flat, _F32(scale), words, i)
        words = words[j:]
    return out


def _halves(raw: NDArray[np.uint64]) -> NDArray[np.uint32]:
    """(2N,) the 32-bit words of N 64-bit outputs, each one's low half first."""
    if sys.byteorder == "little":
        return raw.view(np.uint32)
    return np.stack([raw & 0xFFFFFFFF, raw >> 32], axis=1).reshape(-1).astype(np.uint32)
