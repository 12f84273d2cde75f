"""NumPy's float32 Gaussian draws, faster: the simulated encoder's per-frame feature
noise, bit for bit.

``np.random.default_rng(seed).standard_normal(shape, dtype=np.float32)`` calls the
bit generator through a function pointer for every 32-bit word and the ziggurat
sampler for every number; on a camera frame's (cells × 384) noise that was most of
what the simulated encoder cost. :func:`add_standard_normal_f32` draws the same
numbers from the same words, compiled: PCG64 (NumPy's default bit generator, its
128-bit LCG step and XSL-RR output) fills a block of words from the generator's
state; every word is read at once as the start of a draw (the 99.3 % that fall inside
their ziggurat box take one word and no more); the few that do not — the tail and
the rejection test of NumPy's ``random_standard_normal_f``, with its tables (numba's
translation of them) and its float32/double arithmetic — are walked in stream order,
and the runs of one-word draws between them are scaled and added to the features.
Same words in the same order (the low half of each 64-bit output first, as NumPy's
``next_uint32`` buffers them), same arithmetic: NumPy's result to the last bit
(``tests/sim/perception/test_sim_perception_noise.py`` checks millions of draws, the
tail and rejection branches and a refill of the block included).
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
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
_MULT_HI = np.uint64(2549297995355413924)  # PCG64's 128-bit multiplier
_MULT_LO = np.uint64(4865540595714422341)
_MASK64 = (1 << 64) - 1


@intrinsic
def _mulhi(typingctx, a, b):  # type: ignore[no-untyped-def]
    """High 64 bits of the 128-bit product of two uint64."""
    sig = types.uint64(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i128 = ir.IntType(128)
        p = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
        return builder.trunc(builder.lshr(p, ir.Constant(i128, 64)), ir.IntType(64))

    return sig, codegen


@numba.njit(cache=True, nogil=True, inline="always")
def _is_outside(r: np.uint32) -> bool:
    """Whether word ``r``, read as the start of a draw, falls outside its ziggurat box."""
    return ((r >> np.uint32(9)) & np.uint32(0x0007FFFFF)) >= ki_float[r & np.uint32(0xFF)]


@numba.njit(cache=True, nogil=True)
def _pcg64_fill(
    state: NDArray[np.uint64], out: NDArray[np.uint32], outside: NDArray[np.bool_]
) -> None:
    """Fill ``out`` (2N,) with the 32-bit words of the next N PCG64 outputs (low half
    first), ``outside`` (2N,) with :func:`_is_outside` of each (free work beside the
    LCG's serial chain), and advance ``state`` = (state hi, state lo, inc hi, inc lo)."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    for k in range(out.shape[0] // 2):
        prod_lo = lo * _MULT_LO
        hi = _mulhi(lo, _MULT_LO) + lo * _MULT_HI + hi * _MULT_LO + inc_hi
        lo = prod_lo + inc_lo
        if lo < prod_lo:  # carry
            hi += np.uint64(1)
        v = hi ^ lo
        rot = hi >> np.uint64(58)
        v = (v >> rot) | (v << ((np.uint64(64) - rot) & np.uint64(63)))
        low, high = np.uint32(v & np.uint64(0xFFFFFFFF)), np.uint32(v >> np.uint64(32))
        out[2 * k], out[2 * k + 1] = low, high
        outside[2 * k], outside[2 * k + 1] = _is_outside(low), _is_outside(high)
    state[0], state[1] = hi, lo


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
def _add_run(flat: NDArray[np.float32], i: int, words: NDArray[np.uint32], j: int, n: int, scale):  # type: ignore[no-untyped-def]
    """``flat[i:i+n] += scale * z`` for the one-word draws of ``words[j:j+n]``."""
    for k in range(n):
        r = words[j + k]
        x = _F32(_F32((r >> np.uint32(9)) & np.uint32(0x0007FFFFF)) * wi_float[r & np.uint32(0xFF)])
        # the sign bit without a branch (a coin flip mispredicts): x · ±1 is exact
        sign = _F32(1.0) - _F32(2.0) * _F32((r >> np.uint32(8)) & np.uint32(1))
        flat[i + k] = flat[i + k] + _F32(_F32(x * sign) * scale)


@numba.njit(cache=True, nogil=True)
def _add_normals(
    flat: NDArray[np.float32],
    scale: np.float32,
    words: NDArray[np.uint32],
    outside: NDArray[np.int64],
    i: int,
) -> tuple[int, int]:
    """``flat[i:] += scale * z`` for NumPy's float32 ziggurat draws ``z`` from the words,
    in stream order, while they last; ``outside``: the words outside their box, in
    order. Returns (next index of ``flat``, next word)."""
    n, n_words = flat.shape[0], words.shape[0]
    j, p = 0, 0
    while i < n and j < n_words:
        while p < outside.shape[0] and outside[p] < j:  # words an unlikely draw used up
            p += 1
        stop = outside[p] if p < outside.shape[0] else n_words
        run = min(stop - j, n - i)
        _add_run(flat, i, words, j, run, scale)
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


@numba.njit(cache=True, nogil=True)
def _add_standard_normals(
    flat: NDArray[np.float32], scale: np.float32, state: NDArray[np.uint64], per_draw: float
) -> None:
    """``flat += scale * z``, the words drawn from PCG64 ``state`` a block at a time."""
    n, i = flat.shape[0], 0
    left = np.empty(0, np.uint32)
    while i < n:
        fresh = np.empty(2 * (int(per_draw * (n - i) / 2) + 8), np.uint32)
        flags = np.empty(fresh.shape[0], np.bool_)
        _pcg64_fill(state, fresh, flags)
        words = np.concatenate((left, fresh)) if left.shape[0] else fresh
        if left.shape[0]:
            flags = np.concatenate((np.array([_is_outside(r) for r in left]), flags))
        i, j = _add_normals(flat, scale, words, np.flatnonzero(flags), i)
        left = words[j:].copy()


def add_standard_normal_f32(
    out: NDArray[np.float32], scale: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """``out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(scale)``
    in place, to the last bit (module docstring). ``out``: a C-contiguous float32
    array; ``rng``: a fresh PCG64 generator (nothing drawn from it yet), left as it
    was (the draws come from a copy of its state)."""
    if out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out: a C-contiguous float32 array, got {out.dtype}")
    bitgen = rng.bit_generator
    st = bitgen.state if isinstance(bitgen, np.random.PCG64) else None
    if st is None or st["has_uint32"]:
        raise ValueError("rng: a fresh PCG64 generator (NumPy's default_rng), nothing drawn")
    s, inc = st["state"]["state"], st["state"]["inc"]
    state = np.array([s >> 64, s & _MASK64, inc >> 64, inc & _MASK64], np.uint64)
    _add_standard_normals(out.reshape(-1), _F32(scale), state, _WORDS_PER_DRAW)
    return out
