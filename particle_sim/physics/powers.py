"""x^a for the fixed exponents of the tracer's hot loop, from tables and a short polynomial.

Schiller–Naumann's Re^0.687 (eq. 2.23) is five drag rates a tracer step, and libm's exp(a ln x)
for it took ~14 % of a step (two calls each). Here x = 2^e (m_j + r), m_j = 1 + j / 2^MANTISSA_BITS
the leading mantissa bits, so that

    x^a = (2^e)^a  m_j^a  (1 + d)^a,    d = r / m_j < 2^-MANTISSA_BITS,

the first two factors from tables (made in decimal arithmetic, each rounded once) and the last
from its binomial series to DEGREE (truncation < 1e-16): within a few ulp of x^a, as accurate as
exp(a ln x), whose error grows with |a ln x|. Zero, subnormal, infinite and NaN x take exp(a ln
x) itself.
"""

from __future__ import annotations

import decimal
import math

import numpy as np
from numba import types
from numba.extending import intrinsic

from ..kernel_cache import tracer_jit

MANTISSA_BITS = 10
DEGREE = 4  # (1 + d)^a to d^4, by Estrin's scheme (a short chain of dependent operations)
_SHIFT = 52 - MANTISSA_BITS
_LOW = (1 << _SHIFT) - 1
_J_MASK = (1 << MANTISSA_BITS) - 1
_ULP_OF_ONE = 2.0 ** -52


@intrinsic
def _bits(typingctx, x):
    """The IEEE 754 bits of a float64, as an int64."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.int64))
    return types.int64(types.float64), codegen


def power_tables(a: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For the exponent a (a decimal string): (2^((k - 1023) a) for biased exponents k,
    (1 + j / 2^MANTISSA_BITS)^a and its inverse mantissa 1 / (1 + j / 2^MANTISSA_BITS) for each
    j, the binomial coefficients of (1 + d)^a to DEGREE)."""
    with decimal.localcontext() as ctx:
        ctx.prec = 40
        da, ln2 = decimal.Decimal(a), decimal.Decimal(2).ln()
        scale = np.array([float(((k - 1023) * da * ln2).exp()) for k in range(2048)])
        lead = [1 + decimal.Decimal(j) / (1 << MANTISSA_BITS) for j in range(1 << MANTISSA_BITS)]
        mantissa = np.array([float((da * m.ln()).exp()) for m in lead])
        inverse = np.array([float(1 / m) for m in lead])
        series, term = [], decimal.Decimal(1)
        for n in range(DEGREE + 1):
            series.append(float(term))
            term = term * (da - n) / (n + 1)
    return scale, mantissa, inverse, np.array(series)


@tracer_jit(inline='always')
def table_power(x, a, scale, mantissa, inverse, series):
    """x^a (x > 0) from the tables `power_tables(a)` (the module docstring); exp(a ln x) for x
    zero, subnormal, infinite or NaN."""
    b = _bits(x)
    k = b >> 52
    if k <= 0 or k >= 2047:
        return math.exp(a * math.log(x))
    j = (b >> _SHIFT) & _J_MASK
    d = float(b & _LOW) * _ULP_OF_ONE * inverse[j]
    d2 = d * d
    p = (1.0 + series[1] * d) + d2 * ((series[2] + series[3] * d) + d2 * series[4])
    return scale[k] * mantissa[j] * p
