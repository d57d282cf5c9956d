"""Why a rule system gave its outputs: one decision, read from the compiled module's trace.

    decision = explain(system, {"distance": 3.0, "heading": 0.4, ...})
    decision.inputs      # each input's value and its membership degrees, strongest first
    decision.fired       # the rules that fired, strongest first, with text, line and shares
    decision.outputs     # each output, and whether it fell back to its default
    decision.safety      # each safety constraint: did it apply, and how far did it move the output

A rule's *share* of an output is its firing strength over the summed strengths of the rules that
conclude on that output (in the same role, for an agent's layer): the part of the output's
activation that rule supplied. It is what every defuzzifier weighs a rule by, so it reads the same
for Takagi-Sugeno and Mamdani outputs; it is not a Shapley value.

`explain_rows` does the work for a batch on any compiled module whose rules are `system`'s rules in
the same order (an agent's layer compiles the file with its outputs copied per role; its output
columns then name the copies). The agent side (`fuzzc.agents.explain`) builds on it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import torch

from fuzzc import ir
from fuzzc.errors import FuzzcError, suggest
from fuzzc.language.printer import format_constraint, format_rule

# A conditional safety constraint applies where its condition's degree reaches this (the
# threshold the controller and the agents' shield use: "more true than false").
SAFETY_THRESHOLD = 0.5


@dataclass(frozen=True)
class InputReading:
    name: str
    value: float
    unit: str
    memberships: tuple[tuple[str, float], ...]  # (term, degree), strongest first

    def top(self, count: int = 2) -> tuple[tuple[str, float], ...]:
        return tuple(m for m in self.memberships[:count] if m[1] > 0.0) or self.memberships[:1]


@dataclass(frozen=True)
class RuleFiring:
    index: int  # in system order, the column of `Trace.firing`
    label: str
    block: str
    role: str
    text: str
    line: int | None
    strength: float
    shares: dict[str, float]  # output column name -> share of its activation

    @property
    def fired(self) -> bool:
        return self.strength > 0.0


@dataclass(frozen=True)
class OutputReading:
    name: str
    value: float
    default_used: bool


@dataclass(frozen=True)
class SafetyAction:
    label: str
    output: str
    text: str
    line: int | None
    condition: float | None  # the condition's degree; None for an unconditional constraint
    applies: bool
    before: float
    after: float

    @property
    def acted(self) -> bool:
        return self.after != self.before

    @property
    def change(self) -> float:
        return self.after - self.before


@dataclass(frozen=True)
class Decision:
    """One input row explained (see the module docstring)."""

    system: str
    inputs: tuple[InputReading, ...]
    rules: tuple[RuleFiring, ...]  # every rule, in system order
    outputs: tuple[OutputReading, ...]
    safety: tuple[SafetyAction, ...] = ()
    file: str | None = None

    @property
    def fired(self) -> list[RuleFiring]:
        return sorted((r for r in self.rules if r.fired), key=lambda r: (-r.strength, r.index))

    @property
    def defaults_used(self) -> list[str]:
        return [o.name for o in self.outputs if o.default_used]

    def output(self, name: str) -> float:
        for o in self.outputs:
            if o.name == name:
                return o.value
        raise KeyError(name)

    def to_data(self) -> dict[str, Any]:
        return {
            "system": self.system,
            "file": self.file,
            "inputs": [
                {
                    "name": i.name,
                    "value": i.value,
                    "unit": i.unit,
                    "memberships": {term: degree for term, degree in i.memberships},
                }
                for i in self.inputs
            ],
            "rules_fired": [_rule_data(r) for r in self.fired],
            "outputs": {o.name: _number(o.value) for o in self.outputs},
            "defaults_used": self.defaults_used,
            "safety": [
                {
                    "constraint": s.label,
                    "output": s.output,
                    "text": s.text,
                    "line": s.line,
                    "condition": s.condition,
                    "applies": s.applies,
                    "before": _number(s.before),
                    "after": _number(s.after),
                    "acted": s.acted,
                }
                for s in self.safety
            ],
        }


def _number(value: float) -> float | None:
    return value if math.isfinite(value) else None  # JSON has no NaN


def _rule_data(r: RuleFiring) -> dict[str, Any]:
    return {
        "index": r.index,
        "label": r.label,
        "block": r.block,
        "role": r.role,
        "text": r.text,
        "line": r.line,
        "strength": r.strength,
        "shares": r.shares,
    }


# ------------------------------------------------------------------------------ the work


def rule_entries(system: ir.FuzzySystem) -> list[tuple[ir.RuleBlock, ir.Rule]]:
    return list(system.rules())


def concluding(module_system: ir.FuzzySystem) -> dict[str, list[int]]:
    """output name -> indices (system order) of the rules concluding on it."""
    found: dict[str, list[int]] = {}
    for index, (_, rule) in enumerate(module_system.rules()):
        for conclusion in rule.consequents:
            found.setdefault(conclusion.variable, []).append(index)
    return found


def explain_rows(system: ir.FuzzySystem, module: Any, x: torch.Tensor) -> list[Decision]:
    """Every row of `x` (N, inputs) explained, without the safety section.

    `module` is a compiled `FuzzyModule` whose rules are `system`'s in the same order; `system`
    gives the text shown (pass the learned system to show learned weights).
    """
    entries = rule_entries(system)
    if len(entries) != len(list(module.system.rules())):
        raise FuzzcError("the module's rules are not the system's rules")
    with torch.no_grad():
        y, trace = module(x.to(torch.float64), trace=True)
    firing = trace.firing.to(torch.float64)
    of_output = concluding(module.system)
    output_names = tuple(module.output_names)
    decisions = []
    for row in range(x.shape[0]):
        inputs = []
        for variable in system.inputs:
            degrees = trace.memberships[variable.name][row].tolist()
            pairs = sorted(
                zip((t.name for t in variable.terms), degrees, strict=True),
                key=lambda p: -p[1],
            )
            inputs.append(
                InputReading(
                    variable.name,
                    float(x[row, len(inputs)]),
                    variable.unit or "",
                    tuple((t, float(d)) for t, d in pairs),
                )
            )
        strengths = firing[row].tolist()
        shares: list[dict[str, float]] = [{} for _ in entries]
        for name in output_names:
            indices = of_output.get(name, [])
            total = sum(max(strengths[i], 0.0) for i in indices)
            if total <= 0.0:
                continue
            for i in indices:
                if strengths[i] > 0.0:
                    shares[i][name] = strengths[i] / total
        rules = tuple(
            RuleFiring(
                index,
                trace.rules[index],
                block.name,
                block.role or "advisory",
                format_rule(rule),
                rule.span.line if rule.span is not None else None,
                float(strengths[index]),
                shares[index],
            )
            for index, (block, rule) in enumerate(entries)
        )
        outputs = tuple(
            OutputReading(name, float(y[row, k]), bool(trace.fell_back[row, k]))
            for k, name in enumerate(output_names)
        )
        file = system.span.file if system.span is not None else None
        decisions.append(Decision(system.name, tuple(inputs), rules, outputs, (), file))
    return decisions


def condition_degrees(system: ir.FuzzySystem, x: torch.Tensor) -> torch.Tensor:
    """(N, conditional constraints): each safety condition's degree, on the sets as declared."""
    from fuzzc.analysis.verify import condition_system
    from fuzzc.compiler.compile import compile_system

    conditional = [c for c in system.safety if c.condition is not None]
    if not conditional:
        return x.new_zeros((x.shape[0], 0), dtype=torch.float64)
    inputs = {v.name for v in system.inputs}
    for constraint in conditional:
        assert constraint.condition is not None
        for p in ir.propositions(constraint.condition):
            if p.variable not in inputs:
                raise FuzzcError(
                    f"safety condition reads {p.variable!r}, which is not an input",
                    p.span or constraint.span,
                )
    bare = condition_system(system, [c.condition for c in conditional])
    module = compile_system(bare, "exact", torch.float64)
    with torch.no_grad():
        _, trace = module(x.to(torch.float64), trace=True)
    return trace.firing.to(torch.float64)


def limits(constraint: ir.SafetyConstraint) -> tuple[float, float]:
    lo, hi = constraint.bounds
    if constraint.op == "<=":
        return -math.inf, hi
    if constraint.op == ">=":
        return lo, math.inf
    return lo, hi


def apply_safety(
    system: ir.FuzzySystem, x: torch.Tensor, y: torch.Tensor
) -> tuple[torch.Tensor, list[list[SafetyAction]]]:
    """The outputs after the safety section (in file order), and what each constraint did."""
    degrees = condition_degrees(system, x)
    names = [v.name for v in system.outputs]
    after = y.to(torch.float64).clone()
    actions: list[list[SafetyAction]] = [[] for _ in range(y.shape[0])]
    conditional = 0
    for number, constraint in enumerate(system.safety, start=1):
        if constraint.output not in names:
            raise FuzzcError(
                f"safety constraint on {constraint.output!r}, which is not an output",
                constraint.span,
            )
        column = names.index(constraint.output)
        lo, hi = limits(constraint)
        degree = None
        if constraint.condition is not None:
            degree, conditional = degrees[:, conditional], conditional + 1
        for row in range(y.shape[0]):
            before = float(after[row, column])
            d = None if degree is None else float(degree[row])
            applies = d is None or d >= SAFETY_THRESHOLD
            value = min(max(before, lo), hi) if applies and not math.isnan(before) else before
            after[row, column] = value
            actions[row].append(
                SafetyAction(
                    constraint.name or f"safety {number}",
                    constraint.output,
                    format_constraint(constraint),
                    constraint.span.line if constraint.span is not None else None,
                    d,
                    applies,
                    before,
                    value,
                )
            )
    return after, actions


def parse_values(
    items: Sequence[str], names: Sequence[str], flag: str = "--set"
) -> dict[str, float]:
    """`name=value` items for the inputs `names`; every name must be given once."""
    given: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise FuzzcError(f"{flag} {item!r}: expected name=value")
        if name not in names:
            raise FuzzcError(
                f"{flag} {name}: no input named {name!r}",
                hint=suggest(name, list(names)) or f"inputs: {', '.join(names)}",
            )
        if name in given:
            raise FuzzcError(f"{flag} {name}: given twice")
        try:
            value = float(text)
        except ValueError:
            raise FuzzcError(f"{flag} {name}={text}: {text!r} is not a number") from None
        if math.isnan(value):
            raise FuzzcError(f"{flag} {name}={text}: not a number")
        given[name] = value
    missing = [n for n in names if n not in given]
    if missing:
        raise FuzzcError(
            f"{flag}: missing a value for {', '.join(missing)}",
            hint="give every input, e.g. " + " ".join(f"{flag} {n}=0" for n in names),
        )
    return given


def explain(system: ir.FuzzySystem, values: Mapping[str, float], mode: str = "exact") -> Decision:
    """One input explained, with the safety section applied to the outputs."""
    from fuzzc.compiler.compile import compile_system

    names = [v.name for v in system.inputs]
    missing = [n for n in names if n not in values]
    if missing:
        raise FuzzcError(f"no value for the input {missing[0]!r}")
    x = torch.tensor([[float(values[n]) for n in names]], dtype=torch.float64)
    module = compile_system(system, mode, torch.float64)
    decision = explain_rows(system, module, x)[0]
    y = torch.tensor([[o.value for o in decision.outputs]], dtype=torch.float64)
    after, actions = apply_safety(system, x, y)
    outputs = tuple(replace(o, value=float(after[0, k])) for k, o in enumerate(decision.outputs))
    return replace(decision, outputs=outputs, safety=tuple(actions[0]))


def before_safety(decision: Decision) -> dict[str, float]:
    """Each output as the rules gave it, before any safety constraint moved it."""
    values = {o.name: o.value for o in decision.outputs}
    for action in reversed(decision.safety):
        values[action.output] = action.before if action.acted else values[action.output]
    return values


@dataclass
class Usage:
    """How often each rule fired over many decisions, and how far it moved the action."""

    labels: tuple[str, ...]
    texts: tuple[str, ...]
    lines: tuple[int | None, ...]
    roles: tuple[str, ...]
    fired: list[int] = field(default_factory=list)
    strength: list[float] = field(default_factory=list)  # summed firing strength
    moved: list[float] = field(default_factory=list)  # summed share x |change it was part of|
    decisions: int = 0

    @classmethod
    def of(cls, system: ir.FuzzySystem, labels: Sequence[str]) -> Usage:
        entries = rule_entries(system)
        n = len(entries)
        return cls(
            tuple(labels),
            tuple(format_rule(r) for _, r in entries),
            tuple(r.span.line if r.span is not None else None for _, r in entries),
            tuple(b.role or "advisory" for b, _ in entries),
            [0] * n,
            [0.0] * n,
            [0.0] * n,
        )

    def add(self, decision: Decision, changes: Mapping[str, float]) -> None:
        """Count one decision; `changes[output column]` is how far that output moved the action."""
        self.decisions += 1
        for r in decision.rules:
            if not r.fired:
                continue
            self.fired[r.index] += 1
            self.strength[r.index] += r.strength
            self.moved[r.index] += sum(
                share * abs(changes.get(name, 0.0)) for name, share in r.shares.items()
            )

    @property
    def never_fired(self) -> list[str]:
        return [label for label, count in zip(self.labels, self.fired, strict=True) if not count]

    def rows(self) -> list[dict[str, Any]]:
        n = max(self.decisions, 1)
        return [
            {
                "rule": self.labels[i],
                "role": self.roles[i],
                "line": self.lines[i],
                "text": self.texts[i],
                "fired": self.fired[i],
                "fired_share": self.fired[i] / n,
                "mean_strength": self.strength[i] / self.fired[i] if self.fired[i] else 0.0,
                "moved": self.moved[i] / n,
            }
            for i in range(len(self.labels))
        ]


__all__ = [
    "Decision",
    "InputReading",
    "OutputReading",
    "RuleFiring",
    "SafetyAction",
    "Usage",
    "apply_safety",
    "before_safety",
    "condition_degrees",
    "explain",
    "explain_rows",
    "parse_values",
]
