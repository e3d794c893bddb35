"""Exact polynomialisation of the project's symbolic barrier terms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("pydrake")
import pydrake.symbolic as sym

from resdob.core import InvalidInputError
from resdob.dynamics import PointNominal
from resdob.verification import Polynomializer
from resdob.verification.sos import hocbf_terms

X = np.array([sym.Variable(n) for n in ("x", "y", "theta", "v_x", "v_y", "omega")], dtype=object)
C, S = sym.Variable("c"), sym.Variable("s")


def _circle(x: np.ndarray) -> object:
    return np.sqrt(x[0] * x[0] + x[1] * x[1]) - 0.4


with np.errstate(all="ignore"):
    TERMS = hocbf_terms(PointNominal(), _circle, X, lambda1=2.0, lambda2=3.0)
EXPRS = {"h": TERMS.h, "psi1": TERMS.psi1, "a0": TERMS.a[0], "a1": TERMS.a[1], "b0": TERMS.b0}
_CACHE: dict[str, tuple[Polynomializer, object]] = {}


def _rewrite(which: str) -> tuple[Polynomializer, object]:
    if which not in _CACHE:
        # world coordinates: the distance √(x² + y²) > 0 becomes a positive root
        polys = Polynomializer(trig={X[2]: (C, S)}, positive_roots=True)
        _CACHE[which] = (polys, polys.fraction(EXPRS[which]))
    return _CACHE[which]


def _value(poly: object, env: dict) -> float:
    e = poly.ToExpression()  # type: ignore[attr-defined]
    return float(e.Evaluate({v: env[v.get_name()] for v in e.GetVariables()}))


@given(
    px=st.floats(0.45, 2.0),
    py=st.floats(-2.0, 2.0),
    th=st.floats(-math.pi, math.pi),
    v=st.floats(-1.0, 1.0),
    which=st.sampled_from(sorted(EXPRS)),
)
def test_fraction_equals_the_expression(px: float, py: float, th: float, v: float, which: str) -> None:
    expr = EXPRS[which]
    polys, frac = _rewrite(which)
    env = {"x": px, "y": py, "v_x": v, "c": math.cos(th), "s": math.sin(th)}
    for var, radicand in polys.roots:
        env[var.get_name()] = math.sqrt(max(_value(radicand, env), 0.0))
    want = float(expr.Evaluate({X[0]: px, X[1]: py, X[2]: th, X[3]: v, X[4]: 0.0, X[5]: 0.0}))
    got = _value(frac.num, env) / _value(frac.den, env)  # type: ignore[attr-defined]
    assert got == pytest.approx(want, rel=1e-9, abs=1e-9)
    # every equality the rewrite introduced holds at the point
    for eq in polys.equalities:
        assert _value(eq, env) == pytest.approx(0.0, abs=1e-9)


def test_sqrt_of_a_square_of_a_nonnegative_variable_is_the_variable() -> None:
    r = sym.Variable("r")
    polys = Polynomializer(trig={}, positive={r})
    with np.errstate(all="ignore"):
        frac = polys.fraction(np.sqrt(r * r * 4.0) + 1.0)
    assert not polys.new_vars
    assert frac.num.EqualTo(sym.Polynomial(2.0 * r + 1.0))


def test_unsupported_terms_are_rejected() -> None:
    q = sym.Variable("q")
    polys = Polynomializer(trig={})
    with pytest.raises(InvalidInputError):
        polys.fraction(sym.exp(q))
    with pytest.raises(InvalidInputError):  # a denominator whose sign is unknown
        polys.fraction(1.0 / (q + 1.0))
    with pytest.raises(InvalidInputError):  # an angle outside cos/sin
        Polynomializer(trig={X[2]: (C, S)}).fraction(X[2] * 2.0)
