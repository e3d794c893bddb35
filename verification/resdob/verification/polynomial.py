"""Turn the project's symbolic barrier terms into polynomials, exactly.

The nominal models and barriers are scalar-generic, so evaluating them on Drake
symbolic ``Expression`` gives trees with ``cos θ``, ``sin θ``, square roots
(distances, gradient norms) and divisions. SOS programming needs polynomials.
:class:`Polynomializer` rewrites such a tree into a fraction ``N/D`` of
polynomials in new indeterminates, exactly:

* ``cos θ → c``, ``sin θ → s`` with the equality ``c² + s² − 1 = 0``;
* ``√q → σ`` with ``σ² − q = 0`` and ``σ ≥ 0`` (``√(v²) → v`` directly when ``v``
  is declared non-negative);
* divisions are carried as fractions; every denominator must be a monomial in
  variables declared strictly positive on the region, so multiplying through by
  it preserves the sign of an inequality.

The equalities and sign constraints it collects become part of the region
description of a Positivstellensatz certificate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from resdob.core import InvalidInputError


def _sym() -> Any:
    import pydrake.symbolic as sym

    return sym


def const_poly(value: float) -> Any:
    """A constant Drake ``Polynomial``."""
    sym = _sym()
    return sym.Polynomial({sym.Monomial(): sym.Expression(float(value))})


def var_poly(v: Any) -> Any:
    """The polynomial ``v``."""
    sym = _sym()
    return sym.Polynomial(sym.Monomial(v))


_VARS: dict[int, Any] = {}
"""Variable id → Variable: Drake Variables compare symbolically, so dicts key by id."""


def powers_of(mono: Any) -> dict[int, int]:
    """A monomial's exponents keyed by variable id."""
    out = {}
    for v, k in mono.get_powers().items():
        _VARS[v.get_id()] = v
        out[v.get_id()] = int(k)
    return out


def variable(vid: int) -> Any:
    """The Variable with id ``vid`` (seen before through :func:`powers_of`)."""
    return _VARS[vid]


def register(v: Any) -> int:
    """Remember ``v`` and return its id."""
    _VARS[v.get_id()] = v
    return int(v.get_id())


def monomial_poly(powers: dict[int, int], coeff: float = 1.0) -> Any:
    """``coeff · Π v^k`` for exponents keyed by variable id."""
    sym = _sym()
    if not powers:
        return const_poly(coeff)
    mono = sym.Monomial()
    for vid, k in powers.items():
        mono = mono * sym.Monomial(_VARS[vid], int(k))
    return sym.Polynomial({mono: sym.Expression(float(coeff))})


def _single_monomial(p: Any) -> tuple[dict[int, int], float] | None:
    terms = p.monomial_to_coefficient_map()
    if len(terms) != 1:
        return None
    ((mono, coeff),) = terms.items()
    if coeff.GetVariables().size() != 0:
        return None
    return powers_of(mono), float(coeff.Evaluate())


@dataclass
class Fraction:
    """``num / den`` with ``den`` a positive-signed monomial (see :class:`Polynomializer`)."""

    num: Any
    den: Any

    def __add__(self, other: Fraction) -> Fraction:
        return Fraction(self.num * other.den + other.num * self.den, self.den * other.den)

    def __mul__(self, other: Fraction) -> Fraction:
        return Fraction(self.num * other.num, self.den * other.den)


@dataclass
class Polynomializer:
    """Rewrites symbolic expressions into polynomial fractions (see module doc).

    Attributes:
        trig: Angle variable → ``(c, s)`` indeterminates.
        positive: Variables known to be > 0 on the region (allowed in denominators).
        nonneg: Variables known to be ≥ 0 (``√(v²) = v``).
        positive_roots: Treat every new ``σ = √q`` as > 0 (allowed in denominators);
            the caller asserts that each radicand is > 0 on the region.
    """

    trig: dict[Any, tuple[Any, Any]]
    positive: set[Any] = field(default_factory=set)
    nonneg: set[Any] = field(default_factory=set)
    positive_roots: bool = False
    equalities: list[Any] = field(default_factory=list)
    inequalities: list[Any] = field(default_factory=list)
    new_vars: list[Any] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    roots: list[tuple[Any, Any]] = field(default_factory=list)
    _sqrt_cache: dict[str, Fraction] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Drake Variables compare symbolically (== builds a Formula): key by id.
        self._trig = {register(v): cs for v, cs in self.trig.items()}
        self._pos = {register(v) for v in self.positive}
        self._nonneg = {register(v) for v in self.nonneg} | self._pos
        for c, s in self.trig.values():
            self.equalities.append(var_poly(c) * var_poly(c) + var_poly(s) * var_poly(s) - const_poly(1.0))

    # -- public -------------------------------------------------------------
    def fraction(self, expr: Any) -> Fraction:
        """``expr`` as a :class:`Fraction` with a positive monomial denominator."""
        sym = _sym()
        e = expr if isinstance(expr, sym.Expression) else sym.Expression(expr)
        frac = self._walk(e)
        return self._normalise(frac)

    def polynomial(self, expr: Any) -> Any:
        """``expr`` as a polynomial (raises when a denominator remains)."""
        frac = self.fraction(expr)
        mono = _single_monomial(frac.den)
        if mono is None or mono[0]:
            raise InvalidInputError(f"Polynomializer: {expr} is not polynomial (denominator {frac.den})")
        return frac.num * const_poly(1.0 / mono[1])

    def nonnegative_numerator(self, expr: Any) -> Any:
        """A polynomial with the sign of ``expr`` on the region (numerator × positive factor)."""
        frac = self.fraction(expr)
        return frac.num

    # -- internals ----------------------------------------------------------
    def _normalise(self, frac: Fraction) -> Fraction:
        mono = _single_monomial(frac.den)
        if mono is None:
            raise InvalidInputError(f"Polynomializer: denominator {frac.den} is not a monomial")
        powers, coeff = mono
        if coeff == 0:
            raise InvalidInputError("Polynomializer: zero denominator")
        for v in powers:
            if v not in self._pos:
                raise InvalidInputError(
                    f"Polynomializer: denominator variable {variable(v)} is not declared positive on the region"
                )
        # keep the monomial, fold the constant into the numerator
        return Fraction(frac.num * const_poly(1.0 / coeff), monomial_poly(powers))

    def _walk(self, e: Any) -> Fraction:
        sym = _sym()
        kind = e.get_kind()
        K = sym.ExpressionKind
        one = const_poly(1.0)
        if kind == K.Constant:
            return Fraction(const_poly(e.Evaluate()), one)
        if kind == K.Var:
            v = e.GetVariables()
            (var,) = list(v)
            if var.get_id() in self._trig:
                raise InvalidInputError(f"Polynomializer: angle {var} appears outside cos/sin")
            return Fraction(var_poly(var), one)
        _, args = e.Unapply()
        if kind == K.Add:
            acc = Fraction(const_poly(0.0), one)
            for a in args:
                acc = acc + self._arg(a)
            return self._reduce(acc)
        if kind == K.Mul:
            acc = Fraction(one, one)
            for a in args:
                acc = acc * self._arg(a)
            return self._reduce(acc)
        if kind == K.Div:
            n = self._arg(args[0])
            d = self._arg(args[1])
            inv = self._invert(d)
            return self._reduce(n * inv)
        if kind == K.Pow:
            base, expo = args
            k = float(expo.Evaluate() if isinstance(expo, sym.Expression) else expo)
            b = self._arg(base)
            if float(k).is_integer():
                ki = int(k)
                r = self._pow(b, abs(ki))
                return self._reduce(self._invert(r) if ki < 0 else r)
            if float(2 * k).is_integer():
                root = self._sqrt(b)
                ki = int(2 * k)
                r = self._pow(root, abs(ki))
                return self._reduce(self._invert(r) if ki < 0 else r)
            raise InvalidInputError(f"Polynomializer: unsupported exponent {k}")
        if kind == K.Sqrt:
            return self._sqrt(self._arg(args[0]))
        if kind == K.Abs:
            q = self._reduce(self._arg(args[0]))
            mono = _single_monomial(q.num)
            if mono is not None and all(v in self._nonneg for v in mono[0]):
                return Fraction(monomial_poly(mono[0], abs(mono[1])), q.den)
            return self._sqrt(Fraction(q.num * q.num, q.den * q.den))
        if kind in (K.Cos, K.Sin):
            (arg,) = args
            arg_e = arg if isinstance(arg, sym.Expression) else sym.Expression(arg)
            if arg_e.get_kind() == K.Constant:
                val = math.cos(arg_e.Evaluate()) if kind == K.Cos else math.sin(arg_e.Evaluate())
                return Fraction(const_poly(val), one)
            if arg_e.get_kind() != K.Var:
                raise InvalidInputError(f"Polynomializer: trig of a non-variable argument {arg_e}")
            (var,) = list(arg_e.GetVariables())
            if var.get_id() not in self._trig:
                raise InvalidInputError(f"Polynomializer: {var} is not declared as an angle")
            c, s = self._trig[var.get_id()]
            return Fraction(var_poly(c if kind == K.Cos else s), one)
        raise InvalidInputError(f"Polynomializer: unsupported operation {kind} in {e}")

    def _arg(self, a: Any) -> Fraction:
        sym = _sym()
        if isinstance(a, sym.Expression):
            return self._walk(a)
        if isinstance(a, sym.Variable):
            return self._walk(sym.Expression(a))
        return Fraction(const_poly(float(a)), const_poly(1.0))

    @staticmethod
    def _pow(b: Fraction, k: int) -> Fraction:
        acc = Fraction(const_poly(1.0), const_poly(1.0))
        for _ in range(k):
            acc = acc * b
        return acc

    def _invert(self, d: Fraction) -> Fraction:
        mono = _single_monomial(d.num)
        if mono is None:
            raise InvalidInputError(f"Polynomializer: division by a non-monomial {d.num}")
        return Fraction(d.den, d.num)

    def _reduce(self, frac: Fraction) -> Fraction:
        """Cancel the common monomial factor of numerator and denominator."""
        den = _single_monomial(frac.den)
        if den is None:
            return frac
        powers, coeff = den
        if not powers:
            return Fraction(frac.num * const_poly(1.0 / coeff), const_poly(1.0))
        terms = frac.num.monomial_to_coefficient_map()
        if not terms:
            return Fraction(frac.num, const_poly(1.0))
        common = dict(powers)
        for mono in terms:
            mp = powers_of(mono)
            for v in list(common):
                common[v] = min(common[v], mp.get(v, 0))
                if common[v] == 0:
                    del common[v]
            if not common:
                break
        if not common and coeff == 1.0:
            return frac
        sym = _sym()
        new_terms = {}
        for mono, c in terms.items():
            mp = powers_of(mono)
            for v, k in common.items():
                mp[v] -= k
            new_mono = sym.Monomial()
            for v, k in mp.items():
                if k:
                    new_mono = new_mono * sym.Monomial(variable(v), k)
            new_terms[new_mono] = c * (1.0 / coeff)
        rest = {v: k - common.get(v, 0) for v, k in powers.items() if k - common.get(v, 0)}
        return Fraction(sym.Polynomial(new_terms), monomial_poly(rest))

    def _sqrt(self, q: Fraction) -> Fraction:
        sym = _sym()
        q = self._reduce(q)
        den = _single_monomial(q.den)
        assert den is not None
        dpow, dcoef = den
        # √(n/d) = √(n·d)/d
        radicand = q.num * q.den if dpow else q.num * const_poly(1.0 / dcoef)
        outer_den = q.den if dpow else const_poly(1.0)
        # pull the even part of the common monomial factor out of the root: √(m²q) = m√q
        terms = radicand.monomial_to_coefficient_map()
        common: dict[int, int] | None = None
        for mono_k in terms:
            mp = powers_of(mono_k)
            if common is None:
                common = {v: k for v, k in mp.items() if v in self._nonneg}
            else:
                common = {v: min(k, mp.get(v, 0)) for v, k in common.items() if mp.get(v, 0)}
        half = {v: k // 2 for v, k in (common or {}).items() if k // 2}
        if half and len(terms) > 1:
            factor = monomial_poly(half)
            new_terms = {}
            for mono_k, coef in terms.items():
                mp = powers_of(mono_k)
                nm = sym.Monomial()
                for v, k in mp.items():
                    k2 = k - 2 * half.get(v, 0)
                    if k2:
                        nm = nm * sym.Monomial(variable(v), k2)
                new_terms[nm] = coef
            inner = self._sqrt(Fraction(sym.Polynomial(new_terms), const_poly(1.0)))
            return Fraction(inner.num * factor, outer_den)
        mono = _single_monomial(radicand)
        if mono is not None:
            powers, coeff = mono
            if coeff >= 0 and all(k % 2 == 0 for k in powers.values()) and all(v in self._nonneg for v in powers):
                return Fraction(monomial_poly({v: k // 2 for v, k in powers.items()}, math.sqrt(coeff)), outer_den)
        key = str(radicand.ToExpression())
        if key not in self._sqrt_cache:
            sigma = sym.Variable(f"sqrt{len(self.new_vars)}")
            self.new_vars.append(sigma)
            self._nonneg.add(register(sigma))
            if self.positive_roots:
                self._pos.add(register(sigma))
            self.equalities.append(var_poly(sigma) * var_poly(sigma) - radicand)
            self.inequalities.append(var_poly(sigma))
            self.notes.append(f"{sigma.get_name()} = sqrt({key})")
            self.roots.append((sigma, radicand))
            self._sqrt_cache[key] = Fraction(var_poly(sigma), const_poly(1.0))
        root = self._sqrt_cache[key]
        return Fraction(root.num, outer_den)


def common_denominator(fracs: Iterable[Fraction]) -> tuple[list[Any], Any]:
    """Numerators over the least common monomial denominator, and that denominator."""
    fracs = list(fracs)
    lcm: dict[Any, int] = {}
    monos = []
    for f in fracs:
        mono = _single_monomial(f.den)
        if mono is None:
            raise InvalidInputError("common_denominator: non-monomial denominator")
        powers, coeff = mono
        monos.append((powers, coeff))
        for v, k in powers.items():
            lcm[v] = max(lcm.get(v, 0), k)
    nums = []
    for f, (powers, coeff) in zip(fracs, monos):
        factor = {v: k - powers.get(v, 0) for v, k in lcm.items() if k - powers.get(v, 0)}
        nums.append(f.num * monomial_poly(factor, 1.0 / coeff))
    return nums, monomial_poly(lcm)
