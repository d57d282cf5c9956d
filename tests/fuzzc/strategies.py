"""Hypothesis strategies for random *valid* fuzzy systems (IR that `fuzzc.language.check` accepts).

Shared by every round-trip test (printer, FLL/FIS/FCL interchange, serialisation, compiler):

    from tests.fuzzc.strategies import systems

    @given(systems(max_inputs=2))
    def test_round_trip(system): ...

Every generated system has no check errors (warnings such as unused terms may occur). Names are
mostly plain identifiers; with `exotic_names=True` some are keywords, contain spaces or other
scripts, which the printer must quote. `mamdani_only=True` keeps outputs to integral
defuzzifiers with shaped terms, for formats without Takagi-Sugeno support.
"""

from __future__ import annotations

import keyword

from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.terms import TERM_KINDS

__all__ = [
    "systems",
    "names",
    "universes",
    "shaped_terms",
    "learns",
    "activations",
]

# Built from characters rather than st.from_regex: several times faster to generate.
_PLAIN_NAME = st.builds(
    str.__add__,
    st.sampled_from("abcdefghijklmnopqrstuvwxyz"),
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_", max_size=7),
).filter(lambda n: n not in _LANGUAGE_WORDS and not keyword.iskeyword(n))
# Words of the .fz language: valid identifiers that only print correctly when backquoted.
_LANGUAGE_WORDS = {
    "if", "then", "and", "or", "with", "is", "end", "not", "any", "very", "somewhat",
    "extremely", "seldom", "term", "input", "output", "rules", "rule", "safety", "system",
    "learn", "fixed", "none", "in", "inf", "nan", "on", "off", "true", "false", "default",
    "disabled", "threshold", "role", "advisory", "gating", "additive", "takagi_sugeno",
}  # fmt: skip
_EXOTIC_NAME = st.sampled_from(
    sorted(_LANGUAGE_WORDS)
    + ["two words", "a-b", "x.y", "Ünïcödé", "温度", "back`tick", "back\\slash", "9lives", "ÿ"]
)


def names(exotic: bool = False) -> st.SearchStrategy[str]:
    return st.one_of(_PLAIN_NAME, _EXOTIC_NAME) if exotic else _PLAIN_NAME


def _unique_names(count: int, exotic: bool) -> st.SearchStrategy[list[str]]:
    return st.lists(names(exotic), min_size=count, max_size=count, unique=True)


_NICE = st.sampled_from([0.0, 0.5, 1.0, -1.0, 2.5, 10.0, 0.1, 1e-3, 3.141592653589793])
_FINITE = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@st.composite
def universes(draw: st.DrawFn) -> tuple[float, float]:
    lo = draw(st.one_of(_NICE, _FINITE))
    width = draw(st.one_of(st.sampled_from([1.0, 10.0, 0.5, 100.0]), st.floats(1e-3, 1e4)))
    hi = lo + width
    if not hi > lo:  # lo so large that width vanished in rounding
        hi = lo + abs(lo) * 1e-6 + 1.0
    return lo, hi


def _inside(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.one_of(st.sampled_from([lo, hi, lo + (hi - lo) / 2]), st.floats(lo, hi))


def _positive(scale: float) -> st.SearchStrategy[float]:
    return st.floats(scale * 1e-3, scale * 10).filter(lambda v: v > 0)


@st.composite
def learns(draw: st.DrawFn, lo: float = 0.0, hi: float = 1.0) -> ir.Learn | None:
    choice = draw(st.sampled_from(["none", "none", "learn", "fixed", "bounded"]))
    if choice == "none":
        return None
    if choice == "fixed":
        return ir.Learn(enabled=False)
    if choice == "learn":
        return ir.Learn(enabled=True)
    a, b = sorted(draw(st.lists(_inside(lo, hi), min_size=2, max_size=2)))
    if not a < b:
        a, b = lo, hi
    return ir.Learn(enabled=True, bounds=(a, b))


_SHAPED_KINDS = tuple(
    k for k, v in TERM_KINDS.items() if k not in ("constant", "linear", "function")
)


@st.composite
def shaped_terms(draw: st.DrawFn, name: str, lo: float, hi: float) -> ir.Term:
    """A membership function with parameters that are valid on [lo, hi]."""
    kind = draw(st.sampled_from(_SHAPED_KINDS))
    width = hi - lo
    points = sorted(draw(st.lists(_inside(lo, hi), min_size=4, max_size=4)))
    if not points[0] < points[3]:  # all four coincide: spread them over the universe
        points = [lo, lo + width / 3, lo + 2 * width / 3, hi]
    params: tuple[float, ...]
    if kind == "triangle":
        params = (points[0], points[1], points[3])
    elif kind in ("trapezoid", "pi_shape"):
        params = tuple(points)
    elif kind in ("rectangle", "s_shape", "z_shape", "ramp", "concave", "arc", "semi_ellipse"):
        a, b = points[0], points[3]
        if kind in ("s_shape", "z_shape", "semi_ellipse", "rectangle") and not a < b:
            a, b = lo, hi
        if kind in ("ramp", "concave", "arc") and draw(st.booleans()):
            a, b = b, a  # falling ramps and mirrored concaves/arcs are valid
        if a == b:
            a, b = lo, hi
        params = (a, b)
    elif kind == "gaussian":
        params = (points[1], draw(_positive(width)))
    elif kind == "gaussian_product":
        params = (points[0], draw(_positive(width)), points[2], draw(_positive(width)))
    elif kind == "bell":
        params = (points[1], draw(_positive(width)), draw(st.floats(0.5, 10)))
    elif kind == "sigmoid":
        slope = draw(st.floats(0.1, 50)) * draw(st.sampled_from([1, -1])) / width
        params = (points[1], slope)
    elif kind in ("sigmoid_difference", "sigmoid_product"):
        rising = draw(st.floats(0.1, 50)) / width
        falling = draw(st.floats(0.1, 50)) / width
        params = (points[0], rising, falling, points[3])
        if kind == "sigmoid_product":
            params = (points[0], rising, -falling, points[3])
    elif kind in ("cosine", "spike"):
        params = (points[1], draw(_positive(width)))
    elif kind == "binary":
        params = (points[1], draw(st.sampled_from([float("inf"), float("-inf")])))
    elif kind == "discrete":
        xs = sorted(set(draw(st.lists(_inside(lo, hi), min_size=2, max_size=5))))
        if len(xs) < 2:
            xs = [lo, hi]
        ys = draw(st.lists(st.floats(0, 1), min_size=len(xs), max_size=len(xs)))
        ys[draw(st.integers(0, len(xs) - 1))] = 1.0  # reaches full membership somewhere
        params = tuple(v for pair in zip(xs, ys, strict=True) for v in pair)
    else:  # pragma: no cover - a new kind in fuzzc.terms needs a case here
        raise AssertionError(f"no strategy for term kind {kind}")
    height = draw(st.one_of(st.just(1.0), st.floats(0.05, 1.0)))
    return ir.Term(name, kind, params, height, learn=draw(learns(lo, hi)))


@st.composite
def _takagi_sugeno_term(
    draw: st.DrawFn, name: str, lo: float, hi: float, inputs: tuple[str, ...]
) -> ir.Term:
    kind = draw(st.sampled_from(["constant", "linear", "function"]))
    if kind == "constant":
        return ir.Term(name, kind, (draw(_inside(lo, hi)),), learn=draw(learns(lo, hi)))
    if kind == "linear":
        coefficients = draw(st.lists(_FINITE, min_size=len(inputs) + 1, max_size=len(inputs) + 1))
        return ir.Term(name, kind, tuple(coefficients), learn=draw(learns(lo, hi)))
    plain = [i for i in inputs if i.isascii() and i.isidentifier() and i not in _LANGUAGE_WORDS]
    formula = f"0.5 * {plain[0]} + 1" if plain else "1 + 2 * 0.25"
    return ir.Term(name, kind, (), formula=formula)


@st.composite
def activations(draw: st.DrawFn) -> ir.Activation:
    kind = draw(st.sampled_from(ir.ACTIVATIONS))
    if kind in ("general", "proportional"):
        return ir.Activation(kind)
    if kind == "threshold":
        comparison = draw(st.sampled_from(["==", "!=", "<", "<=", ">", ">="]))
        return ir.Activation(kind, comparison=comparison, threshold=draw(st.floats(0, 1)))
    count = draw(st.integers(1, 5))
    if kind in ("first", "last"):
        threshold = draw(st.one_of(st.none(), st.floats(0, 1)))
        return ir.Activation(kind, count=count, threshold=threshold)
    return ir.Activation(kind, count=count)


_TNORM = st.one_of(st.sampled_from(ir.TNORMS))
_SNORM = st.one_of(st.sampled_from(ir.SNORMS))
_HEDGES = st.lists(st.sampled_from(["very", "somewhat", "extremely", "seldom", "not"]), max_size=2)
_TEXT = st.one_of(
    st.just(""), st.text(max_size=20), st.sampled_from(['with "quotes"', "line\nbreak", "tab\t"])
)


@st.composite
def _proposition(draw: st.DrawFn, variables: tuple[ir.InputVariable | ir.OutputVariable, ...]):
    variable = draw(st.sampled_from(variables))
    if draw(st.integers(0, 9)) == 0:
        return ir.Proposition(variable.name, None, (*draw(_HEDGES), "any"))
    term = draw(st.sampled_from(variable.terms))
    return ir.Proposition(variable.name, term.name, tuple(draw(_HEDGES)))


@st.composite
def _expressions(
    draw: st.DrawFn, inputs: tuple[ir.InputVariable, ...], leaves: int = 6
) -> ir.Expression:
    # Hand-rolled rather than st.recursive: a fresh st.recursive per rule costs more to set up
    # than everything else a system draws.
    choice = draw(st.integers(0, 3)) if leaves > 1 else 0
    if choice == 0:
        return draw(_proposition(inputs))
    if choice == 3:
        return ir.Not(draw(_expressions(inputs, leaves - 1)))
    left_leaves = draw(st.integers(1, leaves - 1))
    left = draw(_expressions(inputs, left_leaves))
    right = draw(_expressions(inputs, leaves - left_leaves))
    return ir.And(left, right) if choice == 1 else ir.Or(left, right)


@st.composite
def _rule(
    draw: st.DrawFn,
    inputs: tuple[ir.InputVariable, ...],
    outputs: tuple[ir.OutputVariable, ...],
    name: str | None,
) -> ir.Rule:
    targets = draw(
        st.lists(
            st.sampled_from(outputs), min_size=1, max_size=len(outputs), unique_by=lambda v: v.name
        )
    )
    consequents = tuple(
        ir.Proposition(v.name, draw(st.sampled_from(v.terms)).name, tuple(draw(_HEDGES)))
        for v in targets
    )
    return ir.Rule(
        antecedent=draw(_expressions(inputs)),
        consequents=consequents,
        weight=draw(st.one_of(st.just(1.0), st.floats(0, 1))),
        name=name,
        enabled=draw(st.booleans()),
        learn_weight=draw(learns()),
    )


def _nodes(expression: ir.Expression) -> list[ir.Expression]:
    if isinstance(expression, ir.Proposition):
        return [expression]
    if isinstance(expression, ir.Not):
        return [expression, *_nodes(expression.operand)]
    return [expression, *_nodes(expression.left), *_nodes(expression.right)]


@st.composite
def systems(
    draw: st.DrawFn,
    max_inputs: int = 3,
    max_outputs: int = 2,
    max_terms: int = 4,
    max_rules: int = 6,
    max_blocks: int = 2,
    exotic_names: bool = False,
    mamdani_only: bool = False,
) -> ir.FuzzySystem:
    """A random FuzzySystem that `fuzzc.language.check.check` accepts without errors."""
    n_inputs = draw(st.integers(1, max_inputs))
    n_outputs = draw(st.integers(1, max_outputs))
    variable_names = draw(_unique_names(n_inputs + n_outputs, exotic_names))

    inputs = []
    for name in variable_names[:n_inputs]:
        lo, hi = draw(universes())
        term_names = draw(_unique_names(draw(st.integers(1, max_terms)), exotic_names))
        inputs.append(
            ir.InputVariable(
                name=name,
                minimum=lo,
                maximum=hi,
                terms=tuple(draw(shaped_terms(t, lo, hi)) for t in term_names),
                description=draw(_TEXT),
                unit=draw(st.one_of(st.none(), st.sampled_from(["m", "rad", "m/s", "°C"]))),
                enabled=draw(st.booleans()),
                lock_range=draw(st.booleans()),
                feature=draw(st.one_of(st.none(), names(exotic_names))),
                learn=draw(learns(lo, hi)),
            )
        )
    input_names = tuple(v.name for v in inputs)

    outputs = []
    actions = draw(st.permutations(range(n_outputs)))
    for index, name in enumerate(variable_names[n_inputs:]):
        lo, hi = draw(universes())
        term_names = draw(_unique_names(draw(st.integers(1, max_terms)), exotic_names))
        takagi_sugeno = not mamdani_only and draw(st.booleans())
        if takagi_sugeno:
            terms = tuple(draw(_takagi_sugeno_term(t, lo, hi, input_names)) for t in term_names)
            defuzzifier = ir.Defuzzifier(
                draw(st.sampled_from(ir.WEIGHTED_DEFUZZIFIERS)),
                ts_type=draw(
                    st.sampled_from(
                        [None, "automatic", "takagi_sugeno", "tsukamoto", "inverse_tsukamoto"]
                    )
                ),
            )
        else:
            terms = tuple(draw(shaped_terms(t, lo, hi)) for t in term_names)
            defuzzifier = ir.Defuzzifier(
                draw(st.sampled_from(ir.INTEGRAL_DEFUZZIFIERS)),
                resolution=draw(st.sampled_from([1000, 100, 101, 2000])),
                sampling=draw(st.sampled_from(["midpoint", "linspace"])),
            )
        outputs.append(
            ir.OutputVariable(
                name=name,
                minimum=lo,
                maximum=hi,
                terms=terms,
                description=draw(_TEXT),
                unit=draw(st.one_of(st.none(), st.just("1"))),
                enabled=draw(st.booleans()),
                aggregation=draw(st.one_of(st.none(), _SNORM)),
                defuzzifier=defuzzifier,
                default=draw(st.one_of(st.just(ir.NAN), _inside(lo, hi))),
                lock_previous=draw(st.booleans()),
                lock_range=draw(st.booleans()),
                action=actions[index] if draw(st.booleans()) else None,
                learn=draw(learns(lo, hi)),
            )
        )
    outputs_t = tuple(outputs)
    inputs_t = tuple(inputs)

    n_blocks = draw(st.integers(1, max_blocks))
    block_names = draw(_unique_names(n_blocks, exotic_names))
    rule_names = iter(draw(_unique_names(max_rules * n_blocks, exotic_names)))
    blocks = []
    for block_name in block_names:
        rules = []
        for _ in range(draw(st.integers(1, max_rules))):
            rule_name = next(rule_names) if draw(st.booleans()) else None
            rules.append(draw(_rule(inputs_t, outputs_t, rule_name)))
        role = draw(st.one_of(st.none(), st.sampled_from(ir.ROLES)))
        nodes = [n for r in rules for n in _nodes(r.antecedent)]
        uses_and = any(isinstance(n, ir.And) for n in nodes)
        uses_or = any(isinstance(n, ir.Or) for n in nodes)
        # Outputs defuzzified by integration need an implication operator.
        needs_implication = any(
            o.defuzzifier.kind in ir.INTEGRAL_DEFUZZIFIERS for o in outputs_t if o.defuzzifier
        )
        blocks.append(
            ir.RuleBlock(
                name=block_name,
                rules=tuple(rules),
                description=draw(_TEXT),
                enabled=draw(st.booleans()),
                conjunction=draw(_TNORM if uses_and else st.one_of(st.none(), _TNORM)),
                disjunction=draw(_SNORM if uses_or else st.one_of(st.none(), _SNORM)),
                implication=draw(_TNORM if needs_implication else st.one_of(st.none(), _TNORM)),
                activation=draw(activations()),
                role=role,
                fusion=draw(st.sampled_from(ir.FUSIONS)) if role == "advisory" else None,
            )
        )

    safety = []
    for _ in range(draw(st.integers(0, 2))):
        output = draw(st.sampled_from(outputs_t))
        a, b = sorted(
            draw(st.lists(_inside(output.minimum, output.maximum), min_size=2, max_size=2))
        )
        op = draw(st.sampled_from(["<=", ">=", "in"]))
        condition = draw(st.one_of(st.none(), _expressions(inputs_t)))
        safety.append(
            ir.SafetyConstraint(
                output=output.name,
                op=op,
                bounds=(a, b) if op == "in" else (a, a),
                condition=condition,
                name=None,
            )
        )

    return ir.FuzzySystem(
        name=draw(names(exotic_names)),
        inputs=inputs_t,
        outputs=outputs_t,
        rule_blocks=tuple(blocks),
        description=draw(_TEXT),
        safety=tuple(safety),
        environment=None,
        learn=draw(learns()),
    )
