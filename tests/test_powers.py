"""physics.powers: x^a from tables, against x^a in 40-digit decimal arithmetic."""

import decimal
import math

import numpy as np
import pytest
from numba import njit

from particle_sim.physics.forces import SN_POWER, drag_factor
from particle_sim.physics.powers import power_tables, table_power


def exact_power(x: float, a: str) -> float:
    with decimal.localcontext() as ctx:
        ctx.prec = 40
        return float((decimal.Decimal(a) * decimal.Decimal(x).ln()).exp())


@njit
def powers(x, a, scale, mantissa, inverse, series):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = table_power(x[i], a, scale, mantissa, inverse, series)
    return out


@pytest.mark.parametrize('a', [SN_POWER, '-0.175', '0.1'])
def test_a_table_power_is_within_a_few_ulp_of_the_exact_power(a):
    x = 10.0 ** np.random.default_rng(3).uniform(-300, 300, 4000)
    x = np.concatenate([x, [1.0, 2.0, 0.5, np.nextafter(2.0, 0.0), 2.2250738585072014e-308]])
    got = powers(x, float(a), *power_tables(a))
    exact = np.array([exact_power(v, a) for v in x])
    assert np.max(np.abs(got - exact) / np.spacing(exact)) <= 4.0


def test_zero_subnormal_infinite_and_nan_take_exp_of_a_log():
    tables = power_tables(SN_POWER)
    x = np.array([0.0, 5e-320, math.inf, math.nan])
    got = powers(x, float(SN_POWER), *tables)
    with np.errstate(divide='ignore'):
        expected = np.exp(float(SN_POWER) * np.log(x))
    np.testing.assert_array_equal(got, expected)


def test_the_schiller_naumann_factor_is_one_plus_0_15_re_to_the_0_687():
    """Re^2 over the drag's whole range: 1 + 0.15 Re^0.687 within 3 ulp of f (exp(0.687 ln Re),
    which the engine used before, was up to 12 ulp off); Stokes is 1."""
    re = 10.0 ** np.random.default_rng(4).uniform(-12, 4, 2000)
    got = np.array([drag_factor(r * r, 1.0) for r in re])
    exact = np.array([float(1 + decimal.Decimal('0.15') * decimal.Decimal(
        exact_power(r, '0.687'))) for r in re])
    assert np.max(np.abs(got - exact) / np.spacing(exact)) <= 3.0
    assert drag_factor(4.0, 0.0) == 1.0 and drag_factor(0.0, 1.0) == 1.0
