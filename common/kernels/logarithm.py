"""The logarithm the lookahead and the target's scores vectorise (:func:`log2`: bit operations and fdlibm's
polynomial in plain IEEE arithmetic, the same on every machine, within 3 ulp of ``numpy.log2``)."""

from __future__ import annotations

import numpy as np
from numba import njit

_LN2_INV = 1.4426950408889634

# fdlibm's minimax coefficients of log(1 + f) = 2 s + s R(s^2), s = f / (2 + f), |s| < 0.1716
# (|R(z) - (log((1 + s) / (1 - s)) - 2 s) / s| < 2^-58.45)
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_FOLD = 0x3FE6A09E667F3BCE  # bits of the smallest folded mantissa: the double after sqrt(1/2)


@njit(cache=True, error_model="numpy", inline="always")
def log2(x):
    """``log2(x)`` for finite ``x >= 0``: ``x = m 2^e`` with ``m`` in ``(sqrt(1/2), sqrt(2)]`` from
    the bits (adding ``1 - _FOLD`` carries into the exponent exactly when the mantissa exceeds
    ``sqrt(2)``), ``ln m = 2 s + s R(s^2)`` with ``s = (m - 1) / (m + 1)`` and fdlibm's polynomial
    ``R``: within 3 ulp of ``numpy.log2`` for normal numbers (0.2 on average, as the series to
    ``s^21`` it replaces), finite for 0 and subnormals (not accurate there).
    Integer bit operations and plain IEEE arithmetic only (no libm, no conversion from int64, no
    branch), so loops calling it vectorise and give the same result on every machine."""
    bits = np.float64(x).view(np.uint64) + np.uint64(0x3FF0000000000000 - _FOLD)
    m = np.uint64((bits & np.uint64(0x000FFFFFFFFFFFFF)) + np.uint64(_FOLD)).view(np.float64)
    # the biased exponent as the low bits of 2^52 (an int64 -> float64 conversion does not vectorise;
    # unsigned: a logical shift, one instruction where AVX2 has no 64-bit arithmetic shift)
    e = np.uint64((bits >> np.uint64(52)) | np.uint64(0x4330000000000000)).view(np.float64) - 4503599627371519.0
    s = (m - 1.0) / (m + 1.0)
    z = s * s
    r = z * (_LG1 + z * (_LG2 + z * (_LG3 + z * (_LG4 + z * (_LG5 + z * (_LG6 + z * _LG7))))))
    return e + (2.0 * s + s * r) * _LN2_INV


@njit(cache=True, error_model="numpy")
def log2_many(x, out):
    """``out[:] = log2(x)`` for finite ``x >= 0`` (:func:`log2` over an array; what the tests measure)."""
    for i in range(x.shape[0]):
        out[i] = log2(x[i])
