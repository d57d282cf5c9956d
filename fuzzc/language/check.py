"""Semantic checks of a FuzzySystem, like a compiler's: every problem at once, each located.

`check(system)` returns errors (the system cannot mean what it says: unknown names, invalid
parameters, bindings to nothing) and warnings (it means something, probably not what was meant:
unused terms, gaps in an input's universe, rules that can never fire, contradicting rules).
Order: as the constructs appear in the file.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from fuzzc import environments, ir
from fuzzc.errors import Diagnostic, FuzzcError, suggest
from fuzzc.language import formula, support
from fuzzc.language.formula import parse_formula
from fuzzc.language.printer import format_number
from fuzzc.terms import TERM_KINDS

_CONSEQUENT_KINDS = ("constant", "linear", "function")
# Kinds whose parameters are points on the universe (a triangle's knots, a ramp's ends).
_KNOTTED = {
    "triangle": "increasing",
    "trapezoid": "increasing",
    "pi_shape": "increasing",
    "rectangle": "increasing",
    "s_shape": "increasing",
    "z_shape": "increasing",
    "semi_ellipse": "increasing",
    "ramp": "distinct",
    "arc": "distinct",
    "concave": "distinct",
}
# Parameters that must be > 0 (index -> name is in TERM_KINDS).
_POSITIVE = {
    "gaussian": (1,),
    "gaussian_product": (1, 3),
    "bell": (1,),
    "cosine": (1,),
    "spike": (1,),
}
_NOT_FIRING_HEDGES = {"not", "any"}  # hedges that can make a zero membership non-zero


@dataclass
class _Report:
    diagnostics: list[Diagnostic] = field(default_factory=list)
    # Look-ups built once per check: variables by name, and each variable's term names.
    variables: dict[str, ir.InputVariable | ir.OutputVariable] = field(default_factory=dict)
    term_names: dict[str, set[str]] = field(default_factory=dict)
    # Inputs that a concluded linear or function term reads: used even if no condition names them.
    read_by_conclusions: set[str] = field(default_factory=set)

    def error(self, message: str, span: ir.Span | None, hint: str | None = None) -> None:
        self.diagnostics.append(Diagnostic("error", message, span, hint))

    def warning(self, message: str, span: ir.Span | None, hint: str | None = None) -> None:
        self.diagnostics.append(Diagnostic("warning", message, span, hint))


def check(system: ir.FuzzySystem) -> list[Diagnostic]:
    """Errors and warnings of `system`, in source order (diagnostics without a span last)."""
    report = _Report()
    for v in (*system.inputs, *system.outputs):
        report.variables.setdefault(v.name, v)
        report.term_names.setdefault(v.name, {t.name for t in v.terms})
    report.read_by_conclusions = _read_by_conclusions(system)
    _check_names(system, report)
    for variable in system.inputs:
        _check_variable(system, variable, report)
    for variable in system.outputs:
        _check_variable(system, variable, report)
        _check_output(variable, report)
    _check_bindings(system, report)
    never = _never_firing_terms(system)
    for block in system.rule_blocks:
        _check_block(system, block, never, report)
    _check_safety(system, report)
    _check_monotone(system, report)
    _check_usage(system, report)
    _check_coverage(system, report)
    _check_learn(system, report)
    _SAMPLES.clear()
    return sorted(report.diagnostics, key=_source_order)


def errors(diagnostics: Iterable[Diagnostic]) -> list[Diagnostic]:
    return [d for d in diagnostics if d.severity == "error"]


def _source_order(d: Diagnostic) -> tuple[int, int, int]:
    if d.span is None:
        return (1, 0, 0)
    return (0, d.span.line, d.span.column)


# ------------------------------------------------------------------------------ names


def _duplicates(
    items: Iterable[tuple[str | None, ir.Span | None]], what: str, report: _Report
) -> None:
    seen: dict[str, ir.Span | None] = {}
    for name, span in items:
        if name is None:
            continue
        if name in seen:
            first = seen[name]
            where = f" (first at {first.line}:{first.column})" if first else ""
            report.error(f"duplicate {what} {name!r}{where}", span)
        else:
            seen[name] = span


def _check_names(system: ir.FuzzySystem, report: _Report) -> None:
    variables = (*system.inputs, *system.outputs)
    _duplicates(((v.name, v.span) for v in variables), "variable", report)
    for v in variables:
        _duplicates(((t.name, t.span) for t in v.terms), f"term of {v.name!r}", report)
    # Unnamed blocks (name "", as the importers make them) cannot clash with each other.
    named_blocks = ((b.name or None, b.span) for b in system.rule_blocks)
    _duplicates(named_blocks, "rule block", report)
    _duplicates(((r.name, r.span) for _, r in system.rules()), "rule name", report)
    _duplicates(((c.name, c.span) for c in system.safety), "safety constraint name", report)


# -------------------------------------------------------------------------- variables


def _finite(value: float) -> bool:
    return math.isfinite(value)


def _check_variable(
    system: ir.FuzzySystem, v: ir.InputVariable | ir.OutputVariable, report: _Report
) -> None:
    kind = "input" if isinstance(v, ir.InputVariable) else "output"
    if not (_finite(v.minimum) and _finite(v.maximum)):
        report.error(
            f"the universe of {v.name!r} must be finite, not "
            f"[{format_number(v.minimum)}, {format_number(v.maximum)}]",
            v.span,
            hint="give the range the variable really takes, e.g. [0, 10]",
        )
        return
    if v.minimum == v.maximum and _weighted(v):
        # Weighted defuzzifiers average the terms' values and never sample the universe, so
        # MATLAB accepts Sugeno outputs with Range=[0 0] (juggler.fis); only learning and
        # plotting need a real range.
        report.warning(
            f"the universe of {v.name!r} is empty; Takagi-Sugeno outputs do not use it, "
            "but learning and plotting do",
            v.span,
            hint="give the range the output really takes, e.g. [lowest, highest] of its terms",
        )
    elif v.minimum >= v.maximum:
        what = "empty" if v.minimum == v.maximum else "inverted"
        report.error(
            f"the universe of {v.name!r} is {what}: "
            f"[{format_number(v.minimum)}, {format_number(v.maximum)}]",
            v.span,
            hint="write it as [lowest, highest] with lowest < highest",
        )
        return
    if not v.terms and v.name not in report.read_by_conclusions:
        report.warning(f"{kind} {v.name!r} has no terms", v.span)
    for term in v.terms:
        _check_term(system, v, term, report)


def _check_term(
    system: ir.FuzzySystem,
    v: ir.InputVariable | ir.OutputVariable,
    term: ir.Term,
    report: _Report,
) -> None:
    label = f"term {term.name!r} of {v.name!r}"
    spec = TERM_KINDS.get(term.kind)
    if spec is None:  # IR from elsewhere (an importer) with a kind fuzzc does not know
        report.error(f"{label}: unknown kind of term {term.kind!r}", term.span)
        return
    params = term.params
    if term.kind in _CONSEQUENT_KINDS and isinstance(v, ir.InputVariable):
        report.error(
            f"{label} is a {term.kind} term, which only outputs can have",
            term.span,
            hint="inputs need membership functions (triangle, gaussian, ...)",
        )
        return
    if not _finite(term.height):
        report.error(f"{label}: the height must be a finite number", term.span)
    elif not spec.has_height and term.height != 1.0:
        report.error(f"{label}: a {term.kind} term has no height", term.span)
    elif spec.has_height and not 0 < term.height <= 1:
        report.warning(f"{label}: height {format_number(term.height)} is outside (0, 1]", term.span)

    if term.kind == "function":
        _check_formula(system, label, term, report)
        return
    if term.kind == "linear":
        expected = len(system.inputs) + 1
        if len(params) != expected:
            report.error(
                f"{label} has {len(params)} coefficients; it needs {expected} "
                f"(one per input: {', '.join(i.name for i in system.inputs)}; then the constant)",
                term.span,
            )
        elif not all(map(_finite, params)):
            report.error(f"{label}: coefficients must be finite numbers", term.span)
        return
    if term.kind == "discrete":
        _check_discrete(v, label, term, report)
        return

    names = spec.params
    if len(params) != len(names):
        report.error(
            f"{label}: a {term.kind} term takes {len(names)} parameter"
            f"{'s' if len(names) != 1 else ''} ({', '.join(names)}), not {len(params)}",
            term.span,
        )
        return
    for name, value in zip(names, params, strict=True):
        if not _finite(value) and not (term.kind == "binary" and name == "direction"):
            report.error(f"{label}: {name} must be a finite number, not {value}", term.span)
            return
    for index in _POSITIVE.get(term.kind, ()):
        if params[index] <= 0:
            report.error(
                f"{label}: {names[index]} must be > 0, not {format_number(params[index])}",
                term.span,
            )
    if term.kind == "bell" and params[2] <= 0:
        report.error(f"{label}: slope must be > 0, not {format_number(params[2])}", term.span)
    if term.kind == "sigmoid" and params[1] == 0:
        report.warning(f"{label}: a slope of 0 makes the sigmoid flat (0.5)", term.span)
    order = _KNOTTED.get(term.kind)
    if order == "increasing":
        if any(a > b for a, b in zip(params, params[1:], strict=False)) or params[0] == params[-1]:
            shown = ", ".join(format_number(p) for p in params)
            report.error(
                f"{label}: the points of a {term.kind} must increase ({', '.join(names)}), "
                f"got ({shown})",
                term.span,
                hint=f"write them left to right, e.g. {term.kind}({', '.join(_example(names))})",
            )
            return
    elif order == "distinct" and params[0] == params[1]:
        report.error(f"{label}: {names[0]} and {names[1]} must differ", term.span)
        return
    if term.kind == "binary" and params[1] == params[0]:
        report.error(f"{label}: direction must differ from start", term.span)
    if not _valid_universe(v):  # an empty Takagi-Sugeno universe: nothing to compare with
        return
    if term.kind == "constant" and not v.minimum <= params[0] <= v.maximum:
        report.warning(
            f"{label}: {format_number(params[0])} lies outside the universe "
            f"[{format_number(v.minimum)}, {format_number(v.maximum)}]",
            term.span,
        )
    if order == "increasing" and (params[-1] < v.minimum or params[0] > v.maximum):
        report.error(
            f"{label} lies entirely outside the universe "
            f"[{format_number(v.minimum)}, {format_number(v.maximum)}]",
            term.span,
            hint="its membership is zero everywhere the variable can be",
        )


def _example(names: tuple[str, ...]) -> list[str]:
    return [str(i) for i in range(len(names))]


def _check_discrete(
    v: ir.InputVariable | ir.OutputVariable, label: str, term: ir.Term, report: _Report
) -> None:
    params = term.params
    if len(params) < 2 or len(params) % 2:
        report.error(f"{label}: a discrete term takes (x, y) points, at least one", term.span)
        return
    if not all(map(_finite, params)):
        report.error(f"{label}: points must be finite numbers", term.span)
        return
    xs, ys = params[0::2], params[1::2]
    if any(a >= b for a, b in zip(xs, xs[1:], strict=False)):
        report.error(
            f"{label}: the x values of a discrete term must increase",
            term.span,
            hint="fuzzylite looks points up by binary search, so they must be sorted",
        )
    if any(not 0 <= y <= 1 for y in ys):
        report.error(f"{label}: membership degrees (y) must lie in [0, 1]", term.span)
    if xs[-1] < v.minimum or xs[0] > v.maximum:
        report.warning(
            f"{label}: every point lies outside the universe "
            f"[{format_number(v.minimum)}, {format_number(v.maximum)}]",
            term.span,
        )


def _check_formula(system: ir.FuzzySystem, label: str, term: ir.Term, report: _Report) -> None:
    if not term.formula or not term.formula.strip():
        report.error(f"{label}: a function term needs a formula", term.span)
        return
    try:
        node = formula.parse_formula(term.formula)
    except FuzzcError as err:
        report.error(f"{label}: the formula does not parse: {err.message}", term.span, err.hint)
        return
    known = {v.name for v in (*system.inputs, *system.outputs)}
    for name in formula.variables(node):
        if name not in known:
            report.error(
                f"{label}: the formula uses {name!r}, which is not a variable",
                term.span,
                hint=suggest(name, known),
            )
    if "pi" in known and formula.calls(node, "pi"):
        report.warning(
            f"{label}: the formula's `pi` is the constant 3.14159..., not the variable 'pi'",
            term.span,
            hint="rename the variable to read it in a formula",
        )


def _check_output(v: ir.OutputVariable, report: _Report) -> None:
    if v.defuzzifier is None:
        report.error(
            f"output {v.name!r} has no defuzzifier",
            v.span,
            hint="add `defuzzifier centroid` (shaped terms) or `defuzzifier weighted_average` "
            "(constant/linear terms)",
        )
    elif v.defuzzifier.kind in ir.INTEGRAL_DEFUZZIFIERS:
        ts = [t for t in v.terms if t.kind in _CONSEQUENT_KINDS]
        if ts:
            report.error(
                f"output {v.name!r}: {v.defuzzifier.kind} integrates membership functions, but "
                f"term {ts[0].name!r} is a {ts[0].kind} (Takagi-Sugeno) term",
                ts[0].span,
                hint="use `defuzzifier weighted_average` for Takagi-Sugeno outputs",
            )
        if v.defuzzifier.resolution > 1_000_000:
            report.warning(
                f"output {v.name!r}: resolution {v.defuzzifier.resolution} makes every "
                "evaluation slow",
                v.span,
                hint="1000 points are fuzzylite's default",
            )
    if math.isinf(v.default):
        report.error(f"output {v.name!r}: the default must be a finite number or nan", v.span)
    elif _finite(v.default) and _valid_universe(v) and not v.minimum <= v.default <= v.maximum:
        report.warning(
            f"output {v.name!r}: default {format_number(v.default)} lies outside the universe "
            f"[{format_number(v.minimum)}, {format_number(v.maximum)}]",
            v.span,
        )


# --------------------------------------------------------------------------- bindings


def _check_bindings(system: ir.FuzzySystem, report: _Report) -> None:
    for v in system.inputs:
        if v.observation is None:
            continue
        shown = f"obs[{', '.join(str(i) for i in v.observation)}]"
        if v.feature is not None:
            report.error(
                f"input {v.name!r} reads both feature {v.feature!r} and {shown}",
                v.span,
                hint="an input reads one thing: a named feature or an observation element",
            )
        if not v.observation or not all(
            isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in v.observation
        ):
            report.error(
                f"input {v.name!r} reads {shown}: an observation index is a whole number >= 0",
                v.span,
            )
    actions: dict[int, ir.OutputVariable] = {}
    for v in system.outputs:
        if v.action is None:
            continue
        if v.action in actions:
            report.error(
                f"outputs {actions[v.action].name!r} and {v.name!r} both act on action {v.action}",
                v.span,
                hint="each action dimension takes one output",
            )
        else:
            actions[v.action] = v
    if system.environment is None:
        return
    features = environments.FEATURES
    named = any(v.feature is not None for v in system.inputs)
    if (
        system.environment not in features
        and not system.environment.startswith("fuzzc/")
        and not named
    ):
        # Any Gymnasium id (CartPole-v1, a user's own): its inputs read `obs[...]`, whose
        # indices `fuzzc train` checks against the observation space (it has the environment).
        return
    if system.environment not in features:
        hint = suggest(system.environment, features)
        if hint is None and not system.environment.startswith("fuzzc/"):
            hint = (
                "named features (`from NAME`) exist on fuzzc's environments only; other "
                "environments' inputs read the observation: `from obs[2]`"
            )
        report.error(
            f"unknown environment {system.environment!r}",
            system.span,
            hint=hint or "known environments: " + ", ".join(features),
        )
        return
    available = features[system.environment]
    for v in system.inputs:
        if v.feature is not None and v.feature not in available:
            report.error(
                f"input {v.name!r} reads feature {v.feature!r}, which "
                f"{system.environment} does not have",
                v.span,
                hint=suggest(v.feature, available) or "its features: " + ", ".join(available),
            )
    action_names = environments.ACTIONS.get(system.environment)
    if action_names is None:
        return
    for v in system.outputs:
        if v.action is not None and v.action >= len(action_names):
            report.error(
                f"output {v.name!r} acts on action {v.action}, but {system.environment} has "
                f"{len(action_names)} action dimension{'s' if len(action_names) != 1 else ''}",
                v.span,
                hint="its actions: "
                + ", ".join(f"{i} {name}" for i, name in enumerate(action_names)),
            )


# ------------------------------------------------------------------------------ rules


def _check_proposition(
    system: ir.FuzzySystem,
    p: ir.Proposition,
    *,
    consequent: bool,
    report: _Report,
) -> bool:
    """Report problems of one proposition; True when it names a real variable and term."""
    variable = report.variables.get(p.variable)
    if variable is None:
        wanted = system.outputs if consequent else system.inputs
        report.error(
            f"unknown variable {p.variable!r}",
            p.span,
            hint=suggest(p.variable, [v.name for v in wanted]),
        )
        return False
    if consequent and isinstance(variable, ir.InputVariable):
        report.error(
            f"{p.variable!r} is an input: a conclusion must be about an output",
            p.span,
            hint="conclusions (after `then`) set outputs; conditions (after `if`) read inputs",
        )
        return False
    if not consequent and isinstance(variable, ir.OutputVariable):
        report.error(
            f"{p.variable!r} is an output: conditions can only read inputs",
            p.span,
            hint="fuzzylite allows feeding an output into other rules; the .fz language does not. "
            "Declare the value as an input instead",
        )
        return False
    if p.term is None:
        if "any" not in p.hedges:
            report.error(f"expected a term after '{p.variable} is'", p.span)
            return False
        if consequent:
            report.error("`any` cannot be concluded: name the term the output takes", p.span)
            return False
        return True
    if "any" in p.hedges:
        report.error("`any` stands alone: it takes no term", p.span)
        return False
    if p.term not in report.term_names[variable.name]:
        report.error(
            f"unknown term {p.term!r} of variable {p.variable!r}",
            p.span,
            hint=suggest(p.term, [t.name for t in variable.terms])
            or "its terms: " + ", ".join(t.name for t in variable.terms),
        )
        return False
    return True


def _walk(expression: ir.Expression) -> list[ir.Expression]:
    """Every node of an expression, parents first, without recursion."""
    if type(expression) is ir.Proposition:  # most conditions of big rule sets are flat
        return [expression]
    nodes: list[ir.Expression] = []
    stack = [expression]
    while stack:
        node = stack.pop()
        nodes.append(node)
        kind = type(node)
        if kind is ir.Not:
            stack.append(node.operand)  # type: ignore[union-attr]
        elif kind is not ir.Proposition:
            stack.append(node.right)  # type: ignore[union-attr]
            stack.append(node.left)  # type: ignore[union-attr]
    return nodes


def _check_block(
    system: ir.FuzzySystem,
    block: ir.RuleBlock,
    never: dict[tuple[str, str], str],
    report: _Report,
) -> None:
    if not block.rules:
        report.warning(f"rule block {block.name!r} has no rules", block.span)
    _check_activation(block, report)
    if block.fusion is not None and block.role not in (None, "advisory"):
        report.error(
            f"rule block {block.name!r}: fusion {block.fusion} only applies to role advisory",
            block.span,
        )
    integral_outputs = {
        v.name
        for v in system.outputs
        if v.defuzzifier is not None and v.defuzzifier.kind in ir.INTEGRAL_DEFUZZIFIERS
    }
    seen: dict[ir.Expression, ir.Rule] = {}
    # Propositions already found sound: a big rule set repeats a few of them many times, and a
    # sound one reports nothing (problems are reported every time, each at its own place).
    sound: set[tuple[str, str | None, tuple[str, ...], bool]] = set()

    def proposition_ok(p: ir.Proposition, consequent: bool) -> bool:
        key = (p.variable, p.term, p.hedges, consequent)
        if type(p.hedges) is tuple and key in sound:
            return True
        ok = _check_proposition(system, p, consequent=consequent, report=report)
        if ok and type(p.hedges) is tuple:
            sound.add(key)
        return ok

    for rule in block.rules:
        nodes = list(_walk(rule.antecedent))
        ok = True
        for node in nodes:
            if isinstance(node, ir.Proposition):
                ok &= proposition_ok(node, False)
            elif isinstance(node, ir.And) and block.conjunction is None:
                report.error(
                    f"this rule uses 'and' but block {block.name!r} has `conjunction none`",
                    rule.span,
                )
            elif isinstance(node, ir.Or) and block.disjunction is None:
                report.error(
                    f"this rule uses 'or' but block {block.name!r} has `disjunction none`",
                    rule.span,
                )
        concluded: set[str] = set()
        for consequent in rule.consequents:
            ok &= proposition_ok(consequent, True)
            if consequent.variable in concluded:
                report.warning(
                    f"this rule concludes on {consequent.variable!r} twice", consequent.span
                )
            concluded.add(consequent.variable)
            if consequent.variable in integral_outputs and block.implication is None:
                report.error(
                    f"block {block.name!r} has `implication none`, but {consequent.variable!r} "
                    "is defuzzified by integration and needs an implication",
                    consequent.span,
                    hint="use `implication minimum` (Mamdani) or `algebraic_product` (Larsen)",
                )
        if not _finite(rule.weight):
            report.error("the rule weight must be a finite number", rule.span)
        elif not 0 <= rule.weight <= 1:
            report.warning(f"rule weight {format_number(rule.weight)} is outside [0, 1]", rule.span)
        elif rule.weight == 0:
            report.warning("this rule has weight 0 and never contributes", rule.span)
        if ok:
            _check_firing(system, rule, nodes, never, report)
            previous = seen.get(rule.antecedent)
            if previous is None:
                seen[rule.antecedent] = rule
            elif _conflicting(previous, rule):
                where = f" at {previous.span.line}:{previous.span.column}" if previous.span else ""
                report.warning(
                    f"this rule has the same condition as the rule{where} but concludes "
                    "differently",
                    rule.span,
                    hint="merge them, or make the conditions differ",
                )


def _conflicting(first: ir.Rule, second: ir.Rule) -> bool:
    """Same output, different term (or hedges): the two rules pull it apart."""
    earlier = {(c.variable): (c.term, c.hedges) for c in first.consequents}
    return any(
        c.variable in earlier and earlier[c.variable] != (c.term, c.hedges)
        for c in second.consequents
    )


def _check_activation(block: ir.RuleBlock, report: _Report) -> None:
    a = block.activation
    label = f"rule block {block.name!r}: activation {a.kind}"
    if a.kind == "threshold" and (a.comparison is None or a.threshold is None):
        report.error(
            f"{label} needs a comparison and a threshold",
            block.span,
            hint="e.g. `threshold >= 0.1`",
        )
    if a.kind in ("first", "last", "highest", "lowest") and a.count is not None and a.count < 1:
        report.error(f"{label} must fire at least 1 rule", block.span)
    if a.kind in ("general", "proportional") and (a.count is not None or a.threshold is not None):
        report.warning(f"{label} takes no count or threshold; they are ignored", block.span)
    if a.kind in ("highest", "lowest") and a.threshold is not None:
        report.warning(f"{label} takes no threshold; it is ignored", block.span)
    if a.threshold is not None and not 0 <= a.threshold <= 1:
        report.warning(
            f"{label}: threshold {format_number(a.threshold)} is outside [0, 1]", block.span
        )


# ---------------------------------------------------------------------- never firing


def _never_firing_terms(system: ir.FuzzySystem) -> dict[tuple[str, str], str]:
    """(input, term) -> why: terms whose membership is zero everywhere on the universe."""
    never: dict[tuple[str, str], str] = {}
    for v in system.inputs:
        if not _valid_universe(v):
            continue
        for term in v.terms:
            degree = _degree(v, term)
            if degree is not None and not (degree > support.NEGLIGIBLE).any():
                never[(v.name, term.name)] = (
                    f"term {term.name!r} of {v.name!r} is zero everywhere on its universe"
                )
    return never


def _weighted(v: ir.InputVariable | ir.OutputVariable) -> bool:
    """Whether `v` is an output with a weighted (Takagi-Sugeno) defuzzifier."""
    return (
        isinstance(v, ir.OutputVariable)
        and v.defuzzifier is not None
        and v.defuzzifier.kind in ir.WEIGHTED_DEFUZZIFIERS
    )


def _valid_universe(v: ir.InputVariable | ir.OutputVariable) -> bool:
    return _finite(v.minimum) and _finite(v.maximum) and v.minimum < v.maximum


# Sample points per variable, for the duration of one check() (variables are compared by
# identity: hashing a variable would hash all its terms).
_SAMPLES: dict[int, tuple[ir.InputVariable | ir.OutputVariable, np.ndarray]] = {}


def _samples(v: ir.InputVariable | ir.OutputVariable) -> np.ndarray:
    cached = _SAMPLES.get(id(v))
    if cached is None or cached[0] is not v:
        cached = (v, support.samples(v))
        _SAMPLES[id(v)] = cached
    return cached[1]


def _degree(v: ir.InputVariable | ir.OutputVariable, term: ir.Term) -> np.ndarray | None:
    if not _valid_params(term):
        return None
    try:
        return support.membership(term, _samples(v))
    except (KeyError, ValueError, IndexError, ZeroDivisionError):
        return None


def _valid_params(term: ir.Term) -> bool:
    spec = TERM_KINDS.get(term.kind)
    if spec is None:
        return False
    if term.kind == "discrete":
        xs = term.params[0::2]
        return len(term.params) >= 2 and len(term.params) % 2 == 0 and list(xs) == sorted(xs)
    if spec.variadic or len(term.params) != len(spec.params):
        return False
    return all(map(_finite, term.params)) or term.kind == "binary"


def _check_firing(
    system: ir.FuzzySystem,
    rule: ir.Rule,
    nodes: list[ir.Expression],
    never: dict[tuple[str, str], str],
    report: _Report,
) -> None:
    # A dead term only kills the rule when nothing can turn its zero into a one: no `not`
    # around it (hedge or operator) and no `or` offering another way.
    if any(isinstance(n, (ir.Or, ir.Not)) for n in nodes):
        return
    propositions = [n for n in nodes if isinstance(n, ir.Proposition)]
    if not never and len({p.variable for p in propositions}) == len(propositions):
        return  # no dead term, and no variable read twice that could contradict itself
    for p in propositions:
        if p.term is not None and not _NOT_FIRING_HEDGES & set(p.hedges):
            why = never.get((p.variable, p.term))
            if why:
                report.warning(f"this rule can never fire: {why}", rule.span)
                return
    # `x is a and x is b` with disjoint supports.
    by_variable: dict[str, list[ir.Proposition]] = defaultdict(list)
    for p in propositions:
        if p.term is not None and not _NOT_FIRING_HEDGES & set(p.hedges):
            by_variable[p.variable].append(p)
    for name, group in by_variable.items():
        terms = {p.term for p in group}
        if len(terms) < 2:
            continue
        variable = system.input(name)
        together = None
        for term_name in sorted(terms):  # type: ignore[type-var]
            degree = _degree(variable, variable.term(term_name))  # type: ignore[arg-type]
            if degree is None:
                break
            alive = degree > support.NEGLIGIBLE
            together = alive if together is None else together & alive
        else:
            if together is not None and not together.any():
                listed = " and ".join(repr(t) for t in sorted(terms))  # type: ignore[type-var]
                report.warning(
                    f"this rule can never fire: {listed} of {name!r} never overlap",
                    rule.span,
                    hint=f"{name!r} cannot be {listed} at once; did you mean 'or'?",
                )
                return


# ----------------------------------------------------------------------------- safety


def _check_safety(system: ir.FuzzySystem, report: _Report) -> None:
    outputs = {v.name: v for v in system.outputs}
    inputs = {v.name for v in system.inputs}
    for c in system.safety:
        output = outputs.get(c.output)
        if output is None:
            hint = (
                f"{c.output!r} is an input; safety limits bound outputs (actions)"
                if c.output in inputs
                else suggest(c.output, outputs)
            )
            report.error(f"safety limit on unknown output {c.output!r}", c.span, hint=hint)
        if c.op not in ("<=", ">=", "in"):
            report.error(f"a safety limit is <=, >= or in, not {c.op!r}", c.span)
        lo, hi = c.bounds
        if not (_finite(lo) and _finite(hi)):
            report.error("safety limits must be finite numbers", c.span)
        elif c.op == "in" and lo > hi:
            report.error(
                f"empty safety range [{format_number(lo)}, {format_number(hi)}]",
                c.span,
                hint="write it as [lowest, highest]",
            )
        elif (
            output is not None
            and _valid_universe(output)
            and (hi < output.minimum or lo > output.maximum)
        ):
            report.warning(
                f"the safety limit lies outside the universe of {c.output!r} "
                f"[{format_number(output.minimum)}, {format_number(output.maximum)}]",
                c.span,
            )
        if c.condition is not None:
            for node in _walk(c.condition):
                if isinstance(node, ir.Proposition):
                    _check_proposition(system, node, consequent=False, report=report)
    for message, span, hint in safety_operator_problems(system):
        report.error(message, span, hint=hint)


def safety_operator_problems(
    system: ir.FuzzySystem,
) -> Iterator[tuple[str, ir.Span | None, str]]:
    """(message, span, hint) for each `and`/`or` of a safety condition its block cannot evaluate.

    Conditions take their operators from the first rule block (`ir.safety_block`), so a file whose
    first block says `conjunction none` cannot use `and` in a condition: the controller, `fuzzc
    verify` and `fuzzc train` would all fail on it, so the checker says so first.
    """
    block = ir.safety_block(system)
    for c in system.safety:
        if c.condition is None:
            continue
        for node in _walk(c.condition):
            for kind, word, operator in (
                (ir.And, "and", block.conjunction),
                (ir.Or, "or", block.disjunction),
            ):
                if isinstance(node, kind) and operator is None:
                    setting = "conjunction" if word == "and" else "disjunction"
                    yield (
                        f"this safety condition uses '{word}' but rule block {block.name!r}, "
                        f"whose operators the conditions use, has `{setting} none`",
                        node.span or c.span,
                        f"declare a {setting} in rule block {block.name!r}, e.g. "
                        f"`{setting} {'minimum' if word == 'and' else 'maximum'}`",
                    )


def _check_monotone(system: ir.FuzzySystem, report: _Report) -> None:
    """`monotone increasing in X`: X an input, each input declared once per output."""
    inputs = {v.name for v in system.inputs}
    outputs = {v.name for v in system.outputs}
    for output in system.outputs:
        seen: dict[str, ir.Monotonicity] = {}
        for m in output.monotone:
            if m.direction not in ir.MONOTONE_DIRECTIONS:
                report.error(f"monotone {m.direction!r}: expected increasing or decreasing", m.span)
            if m.input not in inputs:
                if m.input in outputs:
                    report.error(
                        f"output {output.name!r} is declared monotone in {m.input!r}, which is "
                        "an output",
                        m.span,
                        hint="monotonicity is declared in an input",
                    )
                else:
                    report.error(
                        f"output {output.name!r} is declared monotone in unknown input {m.input!r}",
                        m.span,
                        hint=suggest(m.input, inputs),
                    )
                continue
            first = seen.get(m.input)
            if first is None:
                seen[m.input] = m
                continue
            where = f" (first at {first.span.line}:{first.span.column})" if first.span else ""
            if first.direction == m.direction:
                report.error(
                    f"output {output.name!r} is declared monotone {m.direction} in "
                    f"{m.input!r} twice{where}",
                    m.span,
                )
            else:
                report.error(
                    f"output {output.name!r} is declared both {first.direction} and "
                    f"{m.direction} in {m.input!r}{where}",
                    m.span,
                    hint="both at once would mean it does not depend on it at all: keep one",
                )


# ------------------------------------------------------------------------------ usage


def _check_usage(system: ir.FuzzySystem, report: _Report) -> None:
    used: set[tuple[str, str | None]] = set()
    conditions = [r.antecedent for _, r in system.rules()]
    conditions += [c.condition for c in system.safety if c.condition is not None]
    for condition in conditions:
        for node in _walk(condition):
            if isinstance(node, ir.Proposition):
                used.add((node.variable, node.term))
    for _, rule in system.rules():
        for consequent in rule.consequents:
            used.add((consequent.variable, consequent.term))
    # An input read through a linear/function conclusion is used; its own terms may not be.
    used_variables = {name for name, _ in used} | report.read_by_conclusions
    for v in (*system.inputs, *system.outputs):
        if system.rule_blocks and v.terms and v.name not in used_variables:
            kind = "input" if isinstance(v, ir.InputVariable) else "output"
            report.warning(f"{kind} {v.name!r} is used by no rule", v.span)
            continue
        for term in v.terms:
            if v.name in used_variables and (v.name, term.name) not in used:
                report.warning(
                    f"term {term.name!r} of {v.name!r} is used by no rule",
                    term.span,
                    hint="remove it, or write a rule that uses it",
                )


def _read_by_conclusions(system: ir.FuzzySystem) -> set[str]:
    """Variables read by the linear and function terms that some rule concludes.

    A Takagi-Sugeno output's `linear(...)` term reads every input with a non-zero coefficient,
    and a `function("...")` term every variable its formula names, without any condition
    naming them; those inputs are used (they need no terms of their own).
    """
    concluded = {(c.variable, c.term) for _, rule in system.rules() for c in rule.consequents}
    read: set[str] = set()
    for output in system.outputs:
        for term in output.terms:
            if (output.name, term.name) not in concluded:
                continue
            if term.kind == "linear":
                # One coefficient per input in order, then the constant (`check` reports a
                # wrong count); a zero coefficient ignores its input.
                read.update(
                    v.name
                    for v, coefficient in zip(system.inputs, term.params, strict=False)
                    if coefficient != 0
                )
            elif term.kind == "function" and term.formula:
                read.update(_formula_variables(term.formula))
    return read


def _formula_variables(text: str) -> set[str]:
    """The names a function term's formula reads; none if it does not parse (reported apart)."""
    try:
        node = parse_formula(text)
    except FuzzcError:
        return set()
    return set(formula.variables(node))


# --------------------------------------------------------------------------- coverage


def _check_coverage(system: ir.FuzzySystem, report: _Report) -> None:
    rules = [r for _, r in system.rules()]
    for v in system.inputs:
        if not _valid_universe(v) or not v.terms:
            continue
        if rules and not any(_needs(r.antecedent, v.name) for r in rules):
            # Every rule that reads this input offers another way to fire (`or`), so values
            # no term covers only mean "this input does not matter there" (the tipper's food).
            continue
        x = _samples(v)
        combined = np.zeros_like(x)
        for term in v.terms:
            degree = _degree(v, term)
            if degree is None:  # invalid or consequent-only terms were reported already
                break
            np.maximum(combined, degree, out=combined)
        else:
            for lo, hi in support.uncovered(x, combined):
                report.warning(
                    f"[{_short(lo)}, {_short(hi)}] of {v.name!r} is covered by no term",
                    v.span,
                    hint="rules that need this input cannot fire there; widen a term or add one",
                )


def _needs(expression: ir.Expression, variable: str) -> bool:
    """True when the expression is zero whenever every proposition on `variable` is zero."""

    def can_fire(node: ir.Expression) -> bool:
        if isinstance(node, ir.Proposition):
            return node.variable != variable or bool(_NOT_FIRING_HEDGES & set(node.hedges))
        if isinstance(node, ir.Not):
            return True  # 1 - 0 is 1, and 1 - (anything else) may be non-zero too
        if isinstance(node, ir.And):
            return can_fire(node.left) and can_fire(node.right)
        return can_fire(node.left) or can_fire(node.right)

    return not can_fire(expression)


def _short(value: float) -> str:
    """Interval ends for messages: sample points are exact knots or linspace points."""
    return format_number(float(f"{value:.6g}"))


# ------------------------------------------------------------------------------ learn


def _check_learn(system: ir.FuzzySystem, report: _Report) -> None:
    def bounds(learn: ir.Learn | None, what: str, span: ir.Span | None) -> None:
        if learn is None or learn.bounds is None:
            return
        lo, hi = learn.bounds
        if not (_finite(lo) and _finite(hi)) or lo >= hi:
            report.error(
                f"learn bounds of {what} must be finite with lowest < highest, got "
                f"[{format_number(lo)}, {format_number(hi)}]",
                span,
            )

    bounds(system.learn, "the system", system.span)
    for v in (*system.inputs, *system.outputs):
        bounds(v.learn, repr(v.name), v.span)
        for term in v.terms:
            bounds(term.learn, f"term {term.name!r}", term.span)
    for _, rule in system.rules():
        bounds(rule.learn_weight, "the rule weight", rule.span)
        if rule.learn_weight is not None and rule.learn_weight.bounds is not None:
            lo, hi = rule.learn_weight.bounds
            if lo < 0 or hi > 1:
                report.warning("a rule weight learns outside [0, 1]", rule.span)
