"""The one intermediate representation every path goes through.

parser -> IR -> compiler / printer / exporters -> IR. Plain frozen dataclasses, no torch, no Lark.

Conventions (every producer and consumer relies on them):
- Names of operators, term kinds, defuzzifiers and hedges are the canonical snake_case names listed
  in `fuzzc.terms` and below (`TNORMS`, `SNORMS`, ...). Readers of other formats map to them.
- Term parameters are positional, in fuzzylite's order for that kind (see `fuzzc.terms.TERM_KINDS`).
- `Linear` terms hold one coefficient per *input variable of the system, in declaration order*,
  then the constant; `Function` terms hold their formula text in `formula`.
- Source spans never take part in equality, so `parse(print(ir)) == ir` compares meaning.
- NaN values (a default output of NaN) are canonicalised to one object so that equality holds.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace

# One NaN object: tuple/dataclass equality checks identity first, so systems whose default is NaN
# still compare equal after a round trip.
NAN = float("nan")


def canonical_float(value: float) -> float:
    value = float(value)
    return NAN if math.isnan(value) else value


TNORMS = (
    "minimum",
    "algebraic_product",
    "bounded_difference",
    "drastic_product",
    "einstein_product",
    "hamacher_product",
    "nilpotent_minimum",
)
SNORMS = (
    "maximum",
    "algebraic_sum",
    "bounded_sum",
    "drastic_sum",
    "einstein_sum",
    "hamacher_sum",
    "nilpotent_maximum",
    "normalized_sum",
    "unbounded_sum",
)
HEDGES = ("any", "not", "extremely", "seldom", "somewhat", "very")
ACTIVATIONS = ("general", "proportional", "threshold", "first", "last", "lowest", "highest")
INTEGRAL_DEFUZZIFIERS = (
    "centroid",
    "bisector",
    "smallest_of_maximum",
    "mean_of_maximum",
    "largest_of_maximum",
)
WEIGHTED_DEFUZZIFIERS = ("weighted_average", "weighted_sum")
DEFUZZIFIERS = INTEGRAL_DEFUZZIFIERS + WEIGHTED_DEFUZZIFIERS
ROLES = ("advisory", "gating", "supervisory")
FUSIONS = ("additive", "multiplicative", "mixture")
MONOTONE_DIRECTIONS = ("increasing", "decreasing")


@dataclass(frozen=True)
class Span:
    """Where a construct stands in its source file (1-based line and column)."""

    file: str
    line: int
    column: int
    end_line: int | None = None
    end_column: int | None = None

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


def _span() -> Span | None:
    return field(default=None, compare=False, repr=False)  # type: ignore[return-value]


@dataclass(frozen=True)
class Learn:
    """Whether a parameter group is trained, and optional bounds on its values.

    `bounds` limits every parameter of the group (a term's knots, a rule weight); None means the
    natural limits (the variable's universe for membership parameters, [0, 1] for weights).
    """

    enabled: bool = True
    bounds: tuple[float, float] | None = None


# ---------------------------------------------------------------------------------------- terms


@dataclass(frozen=True)
class Term:
    """A named membership function (or a Takagi-Sugeno consequent) of a variable.

    `kind` is a key of `fuzzc.terms.TERM_KINDS`; `params` are positional in fuzzylite's order.
    `height` scales the membership (fuzzylite's optional trailing height). `learn` overrides the
    variable's setting; None inherits it.
    """

    name: str
    kind: str
    params: tuple[float, ...] = ()
    height: float = 1.0
    formula: str | None = None
    learn: Learn | None = None
    span: Span | None = _span()

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", tuple(canonical_float(p) for p in self.params))
        object.__setattr__(self, "height", canonical_float(self.height))


# ---------------------------------------------------------------------------------- variables


@dataclass(frozen=True)
class InputVariable:
    """An input with its universe of discourse.

    `lock_range` clamps values into the universe before fuzzification (fuzzc's default;
    fuzzylite's files say `lock-range: false`, i.e. unclamped). `feature` binds the input to a
    named environment feature for the agents; `observation` (exclusive with it) to an element of
    the observation itself, by index (`from obs[2]`: (2,); `from obs[1, 3]`: (1, 3)).
    """

    name: str
    minimum: float
    maximum: float
    terms: tuple[Term, ...] = ()
    description: str = ""
    unit: str | None = None
    enabled: bool = True
    lock_range: bool = True
    feature: str | None = None
    learn: Learn | None = None
    observation: tuple[int, ...] | None = None
    span: Span | None = _span()

    def term(self, name: str) -> Term:
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(f"variable {self.name!r} has no term {name!r}")


@dataclass(frozen=True)
class Defuzzifier:
    """How an output's fuzzy set becomes a number.

    Integral defuzzifiers integrate over the universe with `resolution` points. `sampling` says how:
    "midpoint" (fuzzylite: `resolution` midpoints of equal cells) or "linspace" (MATLAB's evalfis:
    `resolution` points including both ends, 101 by default there). Weighted defuzzifiers take
    `ts_type` ("automatic", "takagi_sugeno", "tsukamoto", "inverse_tsukamoto"), as fuzzylite does.
    """

    kind: str
    resolution: int = 1000
    sampling: str = "midpoint"
    ts_type: str | None = None


@dataclass(frozen=True)
class OutputVariable:
    """An output: its universe, terms, aggregation, defuzzifier and default.

    `default` is the value when no rule fires (NaN only when written explicitly). `lock_previous`
    keeps the previous value instead (fuzzylite); `lock_range` clamps the result to the universe.
    `action` binds the output to an action dimension of the agent.
    """

    name: str
    minimum: float
    maximum: float
    terms: tuple[Term, ...] = ()
    description: str = ""
    unit: str | None = None
    enabled: bool = True
    aggregation: str | None = "maximum"
    defuzzifier: Defuzzifier | None = None
    default: float = NAN
    lock_previous: bool = False
    lock_range: bool = False
    action: int | None = None
    learn: Learn | None = None
    span: Span | None = _span()
    # `monotone increasing in INPUT` declarations, in source order
    monotone: tuple[Monotonicity, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "default", canonical_float(self.default))

    def term(self, name: str) -> Term:
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(f"variable {self.name!r} has no term {name!r}")


Variable = InputVariable | OutputVariable


@dataclass(frozen=True)
class Monotonicity:
    """`monotone increasing in INPUT` on an output: a declared property, not a setting.

    `direction` is "increasing" (the output never falls as `input` rises, every other input
    fixed) or "decreasing"; weak, as a non-decreasing function. `fuzzc verify` proves or refutes
    it; nothing else reads it.
    """

    input: str
    direction: str
    span: Span | None = _span()


# -------------------------------------------------------------------------------------- rules


@dataclass(frozen=True)
class Proposition:
    """`variable is [hedges] term`. `term` is None only with the hedge `any`.

    Hedges are listed as written, outermost first: `very somewhat x` applies somewhat, then very.
    """

    variable: str
    term: str | None
    hedges: tuple[str, ...] = ()
    span: Span | None = _span()


@dataclass(frozen=True)
class And:
    left: Expression
    right: Expression
    span: Span | None = _span()


@dataclass(frozen=True)
class Or:
    left: Expression
    right: Expression
    span: Span | None = _span()


@dataclass(frozen=True)
class Not:
    """NOT around a parenthesised antecedent: 1 - its degree."""

    operand: Expression
    span: Span | None = _span()


Expression = Proposition | And | Or | Not


@dataclass(frozen=True)
class Rule:
    """`IF antecedent THEN consequents [WITH weight]`; consequents are propositions on outputs."""

    antecedent: Expression
    consequents: tuple[Proposition, ...]
    weight: float = 1.0
    name: str | None = None
    enabled: bool = True
    learn_weight: Learn | None = None
    span: Span | None = _span()


@dataclass(frozen=True)
class Activation:
    """Which rules fire (fuzzylite's activation methods).

    threshold: fire rules whose degree `comparison` `threshold` (e.g. ">=", 0.5).
    first/last/lowest/highest: fire `count` rules (first/last also need degree >= threshold).
    """

    kind: str = "general"
    count: int | None = None
    comparison: str | None = None
    threshold: float | None = None


@dataclass(frozen=True)
class RuleBlock:
    """Rules with the operators that evaluate them and the role they play for an agent."""

    name: str
    rules: tuple[Rule, ...] = ()
    description: str = ""
    enabled: bool = True
    conjunction: str | None = "minimum"
    disjunction: str | None = "maximum"
    implication: str | None = "minimum"
    activation: Activation = field(default_factory=Activation)
    role: str | None = None
    fusion: str | None = None
    span: Span | None = _span()


# ------------------------------------------------------------------------------------- safety


@dataclass(frozen=True)
class SafetyConstraint:
    """A hard limit on an action: `[IF cond THEN] output <= / >= value` or `output in [lo, hi]`.

    `op` is "<=", ">=" or "in"; for "in", `bounds` holds (lo, hi), otherwise `bounds` is
    (value, value). With no condition the limit always holds.
    """

    output: str
    op: str
    bounds: tuple[float, float]
    condition: Expression | None = None
    name: str | None = None
    span: Span | None = _span()


# ------------------------------------------------------------------------------------- system


@dataclass(frozen=True)
class FuzzySystem:
    """A whole fuzzy system: what `.fz`, FLL, FIS and FCL files describe."""

    name: str
    inputs: tuple[InputVariable, ...] = ()
    outputs: tuple[OutputVariable, ...] = ()
    rule_blocks: tuple[RuleBlock, ...] = ()
    description: str = ""
    safety: tuple[SafetyConstraint, ...] = ()
    environment: str | None = None
    learn: Learn | None = None
    span: Span | None = _span()

    # Look-ups -------------------------------------------------------------------------------
    def input(self, name: str) -> InputVariable:
        for v in self.inputs:
            if v.name == name:
                return v
        raise KeyError(f"system {self.name!r} has no input {name!r}")

    def output(self, name: str) -> OutputVariable:
        for v in self.outputs:
            if v.name == name:
                return v
        raise KeyError(f"system {self.name!r} has no output {name!r}")

    def variable(self, name: str) -> Variable:
        for v in (*self.inputs, *self.outputs):
            if v.name == name:
                return v
        raise KeyError(f"system {self.name!r} has no variable {name!r}")

    def rules(self) -> Iterator[tuple[RuleBlock, Rule]]:
        for block in self.rule_blocks:
            for rule in block.rules:
                yield block, rule

    def term_learn(self, variable: Variable, term: Term) -> Learn:
        """The effective learn setting of a term: term, then variable, then system, then fixed."""
        for setting in (term.learn, variable.learn, self.learn):
            if setting is not None:
                return setting
        return Learn(enabled=False)

    def weight_learn(self, rule: Rule) -> Learn:
        for setting in (rule.learn_weight, self.learn):
            if setting is not None:
                return setting
        return Learn(enabled=False)


def propositions(expression: Expression) -> Iterator[Proposition]:
    """Every proposition of an antecedent, left to right."""
    if isinstance(expression, Proposition):
        yield expression
    elif isinstance(expression, Not):
        yield from propositions(expression.operand)
    else:
        yield from propositions(expression.left)
        yield from propositions(expression.right)


def safety_block(system: FuzzySystem) -> RuleBlock:
    """The block whose conjunction and disjunction evaluate the safety conditions: the first."""
    return system.rule_blocks[0] if system.rule_blocks else RuleBlock("safety")


def condition_block(
    system: FuzzySystem,
    conditions: Sequence[Expression],
    operators: tuple[str | None, str | None] | None = None,
) -> tuple[tuple[OutputVariable, ...], RuleBlock]:
    """One output per condition whose value is the condition's firing degree (a rule concluding
    the constant 1 into a weighted sum, default 0), and the block of those rules.

    The operators are `operators` (conjunction, disjunction) or those of `safety_block`. The
    outputs' names are not .fz identifiers, so they cannot clash with a file's own.
    """
    template = safety_block(system)
    conjunction, disjunction = operators or (template.conjunction, template.disjunction)
    outputs, rules = [], []
    for i, condition in enumerate(conditions):
        name = f"safety condition {i}"
        outputs.append(
            OutputVariable(
                name,
                0.0,
                1.0,
                terms=(Term("holds", "constant", (1.0,)),),
                aggregation=None,
                defuzzifier=Defuzzifier("weighted_sum", ts_type="takagi_sugeno"),
                default=0.0,
            )
        )
        rules.append(Rule(condition, (Proposition(name, "holds"),)))
    block = RuleBlock(
        "safety conditions",
        tuple(rules),
        conjunction=conjunction,
        disjunction=disjunction,
        implication=template.implication,
    )
    return tuple(outputs), block


def mark_all(system: FuzzySystem, learn: Learn | None) -> FuzzySystem:
    """The system with every variable, term and rule weight (and the system) marked `learn`:
    `Learn()` makes everything learnable, None leaves every mark off (everything as written)."""

    def variable(v):  # type: ignore[no-untyped-def]
        return replace(v, learn=learn, terms=tuple(replace(t, learn=learn) for t in v.terms))

    blocks = tuple(
        replace(b, rules=tuple(replace(r, learn_weight=learn) for r in b.rules))
        for b in system.rule_blocks
    )
    return replace(
        system,
        learn=learn,
        inputs=tuple(variable(v) for v in system.inputs),
        outputs=tuple(variable(v) for v in system.outputs),
        rule_blocks=blocks,
    )


def strip_spans(obj):  # type: ignore[no-untyped-def]
    """A copy without source spans (spans never affect equality; this is for printing reprs)."""
    if isinstance(obj, tuple):
        return tuple(strip_spans(o) for o in obj)
    if hasattr(obj, "__dataclass_fields__"):
        changes = {
            name: strip_spans(getattr(obj, name))
            for name in obj.__dataclass_fields__
            if name != "span"
        }
        if "span" in obj.__dataclass_fields__:
            changes["span"] = None
        return replace(obj, **changes)
    return obj
