"""NumPy's float32 Gaussian draws, faster: the simulated encoder's per-frame feature
noise, bit for bit.

``np.random.default_rng(seed).standard_normal(shape, dtype=np.float32)`` calls the
bit generator through a function pointer for every 32-bit word and the ziggurat
sampler through another for every number; on a camera frame's (cells × 384) noise
that was most of what the simulated encoder cost. :func:`add_standard_normal_f32`
draws the same numbers in one compiled loop: PCG64 (NumPy's default bit generator:
its 128-bit LCG step and XSL-RR output, each 64-bit output giving its low 32 bits
first, as NumPy's ``next_uint32`` buffers them) feeds NumPy's
``random_standard_normal_f`` — its ziggurat tables (numba's copy of them), its
float32 arithmetic, its tail and its rejection test (which NumPy's C evaluates in
double) — and each draw, scaled, is added to the features where it is drawn. Same
words in the same order, same arithmetic: NumPy's result to the last bit
(``tests/sim/perception/test_sim_perception_noise.py`` checks millions of draws, the
tail and the rejection branch included).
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


@numba.njit(cache=True, nogil=True)
def _add_standard_normals(
    flat: NDArray[np.float32], scale: np.float32, state: NDArray[np.uint64]
) -> None:
    """``flat += scale * z``, ``z`` NumPy's float32 ziggurat draws from the PCG64
    ``state`` = (state hi, state lo, inc hi, inc lo) of a fresh generator."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    kept, has_kept = _U32(0), False
    for i in range(flat.shape[0]):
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
        flat[i] = flat[i] + _F32(x * scale)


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
    _add_standard_normals(out.reshape(-1), _F32(scale), state)
    return out
