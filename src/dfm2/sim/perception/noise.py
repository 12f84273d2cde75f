"""NumPy's float32 Gaussian draws and row norms, faster: the simulated encoder's
per-frame feature noise and normalisation, bit for bit.

``np.random.default_rng(seed).standard_normal(shape, dtype=np.float32)`` calls the
bit generator through a function pointer for every 32-bit word and the ziggurat
sampler through another for every number; on a camera frame's (cells × 384) noise
that was most of what the simulated encoder cost, and normalising the cells
(``np.linalg.norm``, a division) took two more passes and a temporary as large.
Here it is one compiled loop. PCG64 (NumPy's default bit generator: its 128-bit LCG
step and XSL-RR output, each 64-bit output giving its low 32 bits first, as NumPy's
``next_uint32`` buffers them) feeds NumPy's ``random_standard_normal_f`` — its
ziggurat tables (numba's copy of them), its float32 arithmetic, its tail and its
rejection test (which NumPy's C evaluates in double) — and each draw, scaled, is
added where it is drawn (:func:`add_standard_normal_f32`); :func:`noisy_unit_rows`
then divides each row by its norm, summed as ``np.add.reduce`` sums (NumPy's
pairwise summation). Same words in the same order, same arithmetic: NumPy's result
to the last bit (``tests/sim/perception/test_sim_perception_noise.py`` checks
millions of draws, the tail and the rejection branch included, and row lengths on
each side of the summation's block sizes).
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
_U32 = np.uint32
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
def _next_word(hi, lo, inc_hi, inc_lo, kept, has_kept):  # type: ignore[no-untyped-def]
    """NumPy's ``next_uint32`` on PCG64: (word, hi, lo, kept, has_kept). The state is
    (hi, lo) with increment (inc_hi, inc_lo); ``kept``: the high half of the last
    output, not yet used (``has_kept``)."""
    if has_kept:
        return kept, hi, lo, kept, False
    prod_lo = lo * _MULT_LO
    hi = _mulhi(lo, _MULT_LO) + lo * _MULT_HI + hi * _MULT_LO + inc_hi
    lo = prod_lo + inc_lo
    if lo < prod_lo:  # carry
        hi += np.uint64(1)
    v = hi ^ lo
    rot = hi >> np.uint64(58)
    v = (v >> rot) | (v << ((np.uint64(64) - rot) & np.uint64(63)))
    return _U32(v & np.uint64(0xFFFFFFFF)), hi, lo, _U32(v >> np.uint64(32)), True


@numba.njit(cache=True, nogil=True, inline="always")
def _uniform(r: np.uint32) -> np.float32:
    """NumPy's ``next_float`` of word ``r``: its top 24 bits / 2**24."""
    return _F32(_F32(r >> _U32(8)) * _F32(1.0) / _F32(16777216.0))


@numba.njit(cache=True, nogil=True, inline="always")
def _draw(hi, lo, inc_hi, inc_lo, kept, has_kept):  # type: ignore[no-untyped-def]
    """One of NumPy's float32 ziggurat draws: (z, hi, lo, kept, has_kept), the
    generator's state as :func:`_next_word` keeps it."""
    while True:
        r, hi, lo, kept, has_kept = _next_word(hi, lo, inc_hi, inc_lo, kept, has_kept)
        idx = r & _U32(0xFF)
        rabs = (r >> _U32(9)) & _U32(0x0007FFFFF)
        x = _F32(_F32(rabs) * wi_float[idx])
        # the sign bit without a branch (a coin flip mispredicts): x · ±1 is exact
        x = _F32(x * (_F32(1.0) - _F32(2.0) * _F32((r >> _U32(8)) & _U32(1))))
        if rabs < ki_float[idx]:  # 99.3 % of the draws
            break
        if idx == 0:  # the tail
            while True:
                u, hi, lo, kept, has_kept = _next_word(hi, lo, inc_hi, inc_lo, kept, has_kept)
                v, hi, lo, kept, has_kept = _next_word(hi, lo, inc_hi, inc_lo, kept, has_kept)
                xx = _F32(-ziggurat_nor_inv_r_f * np.log1p(_F32(-_uniform(u))))
                yy = _F32(-np.log1p(_F32(-_uniform(v))))
                if _F32(yy + yy) > _F32(xx * xx):
                    break
            x = _F32(ziggurat_nor_r_f + xx)
            if (rabs >> _U32(8)) & _U32(1):
                x = -x
            break
        u, hi, lo, kept, has_kept = _next_word(hi, lo, inc_hi, inc_lo, kept, has_kept)
        y = _F32(_F32(fi_float[idx - 1] - fi_float[idx]) * _uniform(u) + fi_float[idx])
        # NumPy's C compares in double here: exp(-0.5 * x * x), x promoted
        if np.float64(y) < np.exp(-0.5 * np.float64(x) * np.float64(x)):
            break
    return x, hi, lo, kept, has_kept


@numba.njit(cache=True, nogil=True)
def _add_standard_normals(
    flat: NDArray[np.float32], scale: np.float32, state: NDArray[np.uint64]
) -> None:
    """``flat += scale * z``, ``z`` NumPy's float32 ziggurat draws from the PCG64
    ``state`` = (state hi, state lo, inc hi, inc lo) of a fresh generator."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    kept, has_kept = _U32(0), False
    for i in range(flat.shape[0]):
        x, hi, lo, kept, has_kept = _draw(hi, lo, inc_hi, inc_lo, kept, has_kept)
        flat[i] = flat[i] + _F32(x * scale)


@numba.njit(cache=True, nogil=True, inline="always")
def _block_sum(a: NDArray[np.float32], lo: int, n: int) -> np.float32:
    """NumPy's float32 ``pairwise_sum_FLOAT`` of a block of ``a[lo:lo + n]``, n ≤ 128:
    in order below 8, else 8 running sums, combined as a tree, then the rest."""
    if n < 8:
        res = _F32(0.0)
        for i in range(n):
            res = _F32(res + a[lo + i])
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        k = lo + i
        r0, r1 = _F32(r0 + a[k]), _F32(r1 + a[k + 1])
        r2, r3 = _F32(r2 + a[k + 2]), _F32(r3 + a[k + 3])
        r4, r5 = _F32(r4 + a[k + 4]), _F32(r5 + a[k + 5])
        r6, r7 = _F32(r6 + a[k + 6]), _F32(r7 + a[k + 7])
        i += 8
    res = _F32(_F32(_F32(r0 + r1) + _F32(r2 + r3)) + _F32(_F32(r4 + r5) + _F32(r6 + r7)))
    while i < n:
        res = _F32(res + a[lo + i])
        i += 1
    return res


@numba.njit(cache=True, nogil=True)
def _pairwise_sum(
    a: NDArray[np.float32], n: int, tasks: NDArray[np.int64], sums: NDArray[np.float32]
) -> np.float32:
    """NumPy's float32 pairwise summation of ``a[:n]`` (``np.add.reduce``'s rounding):
    blocks of ≤ 128 (:func:`_block_sum`), a longer run split in halves (rounded down
    to a multiple of 8) and their sums added. Without recursion (numba cannot cache a
    recursive function): a stack of tasks (lo, n; n = -1: add the last two sums),
    ``tasks`` (S, 2) and ``sums`` (S,) its scratch."""
    top, depth = 0, 0
    tasks[0, 0], tasks[0, 1] = 0, n
    while top >= 0:
        lo, m = tasks[top, 0], tasks[top, 1]
        top -= 1
        if m < 0:
            depth -= 1
            sums[depth - 1] = _F32(sums[depth - 1] + sums[depth])
        elif m <= 128:
            sums[depth] = _block_sum(a, lo, m)
            depth += 1
        else:
            half = m // 2
            half -= half % 8
            tasks[top + 1, 0], tasks[top + 1, 1] = 0, -1  # then add the halves' sums
            tasks[top + 2, 0], tasks[top + 2, 1] = lo + half, m - half  # then the right
            tasks[top + 3, 0], tasks[top + 3, 1] = lo, half  # the left half first
            top += 3
    return sums[0]


@numba.njit(cache=True, nogil=True)
def _unit_rows(
    x: NDArray[np.float32], scale: np.float32, state: NDArray[np.uint64], noisy: bool
) -> None:
    """Row by row: add the draws (if ``noisy``), then divide by the row's norm (at
    least 1e-12) as ``np.linalg.norm(x, axis=1)`` computes it."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    kept, has_kept = _U32(0), False
    n_rows, d = x.shape
    squares = np.empty(d, np.float32)
    tasks, sums = np.empty((192, 2), np.int64), np.empty(64, np.float32)  # 2⁶⁴ elements
    floor = _F32(1e-12)
    for row in range(n_rows):
        if noisy:
            for j in range(d):
                z, hi, lo, kept, has_kept = _draw(hi, lo, inc_hi, inc_lo, kept, has_kept)
                x[row, j] = x[row, j] + _F32(z * scale)
        for j in range(d):
            squares[j] = _F32(x[row, j] * x[row, j])
        norm = np.sqrt(_F32(_F32(0.0) + _pairwise_sum(squares, d, tasks, sums)))
        if not norm > floor and norm == norm:  # np.maximum keeps a NaN
            norm = floor
        for j in range(d):
            x[row, j] = _F32(x[row, j] / norm)


def _pcg64_state(rng: np.random.Generator) -> NDArray[np.uint64]:
    """(state hi, state lo, inc hi, inc lo) of a fresh PCG64 generator."""
    bitgen = rng.bit_generator
    st = bitgen.state if isinstance(bitgen, np.random.PCG64) else None
    if st is None or st["has_uint32"]:
        raise ValueError("rng: a fresh PCG64 generator (NumPy's default_rng), nothing drawn")
    s, inc = st["state"]["state"], st["state"]["inc"]
    return np.array([s >> 64, s & _MASK64, inc >> 64, inc & _MASK64], np.uint64)


def _check_out(out: NDArray[np.float32]) -> None:
    if out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out: a C-contiguous float32 array, got {out.dtype}")


def noisy_unit_rows(
    out: NDArray[np.float32], scale: float, rng: np.random.Generator | None
) -> NDArray[np.float32]:
    """The simulated encoder's last step, in place, in one pass: ``out`` (N, D) +=
    ``rng.standard_normal(out.shape, dtype=np.float32) * np.float32(scale)`` (no noise
    if ``rng`` is None), then ``out /= np.maximum(np.linalg.norm(out, axis=1,
    keepdims=True), 1e-12)`` — each to the last bit of NumPy's (module docstring)."""
    _check_out(out)
    if out.ndim != 2:
        raise ValueError(f"out: an (N, D) array, got shape {out.shape}")
    state = np.zeros(4, np.uint64) if rng is None else _pcg64_state(rng)
    _unit_rows(out, _F32(scale), state, rng is not None)
    return out


def add_standard_normal_f32(
    out: NDArray[np.float32], scale: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """``out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(scale)``
    in place, to the last bit (module docstring). ``out``: a C-contiguous float32
    array; ``rng``: a fresh PCG64 generator (nothing drawn from it yet), left as it
    was (the draws come from a copy of its state)."""
    _check_out(out)
    _add_standard_normals(out.reshape(-1), _F32(scale), _pcg64_state(rng))
    return out
