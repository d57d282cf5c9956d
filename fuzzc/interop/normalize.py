"""What a format canonicalises: the IR a system has after an export and an import.

`canonical(system, fmt)` rewrites a system into the form that reading back an export of it gives,
without changing any output value; round-trip tests compare `canonical(read(write(s)))` with
`canonical(s)`. Every rewrite here is listed in docs/interchange.md:

- both formats: repeated term names get suffixes (`out1mf`, `out1mf_2`); metadata dropped
  (descriptions, units, learn settings, feature, observation and action bindings,
  environment); a weighted defuzzifier's `automatic` type resolved the way fuzzylite infers it
  from the terms.
- FIS only: rule names dropped; antecedents flattened into one connective over the inputs in
  declaration order, `not (x is a)` written as the hedge `not`; consequents in output order; one
  set of operators for all blocks (the first block's that is set); a single block's name dropped;
  Sugeno systems without implication and aggregation; integral defuzzifiers at fuzzylite's
  default resolution (a .fis file states none).
"""

from __future__ import annotations

from dataclasses import replace

from fuzzc import ir
from fuzzc.interop.common import chain, flat_connective, inferred_ts_type, unique_names


def canonical(system: ir.FuzzySystem, fmt: str) -> ir.FuzzySystem:
    system = _without_metadata(system)
    system = replace(system, outputs=tuple(_resolved_ts_type(o) for o in system.outputs))
    if fmt == "fis":
        system = _fis(system)
    return system


def _without_metadata(system: ir.FuzzySystem) -> ir.FuzzySystem:
    def term(t: ir.Term) -> ir.Term:
        return replace(t, learn=None)

    def renamed(terms: tuple[ir.Term, ...]) -> tuple[ir.Term, ...]:
        # Rules mean the first of repeated names (fuzzylite); readers give the others suffixes.
        names = unique_names([t.name for t in terms])
        return tuple(replace(t, name=n) for t, n in zip(terms, names, strict=True))

    system = replace(
        system,
        inputs=tuple(replace(v, terms=renamed(v.terms)) for v in system.inputs),
        outputs=tuple(replace(v, terms=renamed(v.terms)) for v in system.outputs),
    )

    inputs = tuple(
        replace(v, description="", unit=None, feature=None, observation=None, learn=None,
                terms=tuple(term(t) for t in v.terms))
        for v in system.inputs
    )  # fmt: skip
    outputs = tuple(
        replace(v, description="", unit=None, action=None, learn=None,
                terms=tuple(term(t) for t in v.terms))
        for v in system.outputs
    )  # fmt: skip
    blocks = tuple(
        replace(b, description="", rules=tuple(replace(r, learn_weight=None) for r in b.rules))
        for b in system.rule_blocks
    )
    return replace(
        system,
        description="",
        environment=None,
        learn=None,
        inputs=inputs,
        outputs=outputs,
        rule_blocks=blocks,
    )


def _resolved_ts_type(output: ir.OutputVariable) -> ir.OutputVariable:
    d = output.defuzzifier
    if d is None or d.kind not in ir.WEIGHTED_DEFUZZIFIERS or d.ts_type not in (None, "automatic"):
        return output
    return replace(output, defuzzifier=replace(d, ts_type=inferred_ts_type(output)))


def _fis(system: ir.FuzzySystem) -> ir.FuzzySystem:
    outputs = []
    for o in system.outputs:
        d = o.defuzzifier
        if d is not None and d.kind in ir.INTEGRAL_DEFUZZIFIERS:
            o = replace(o, defuzzifier=ir.Defuzzifier(d.kind))
        outputs.append(o)
    weighted = bool(outputs) and all(
        o.defuzzifier is not None and o.defuzzifier.kind in ir.WEIGHTED_DEFUZZIFIERS
        for o in outputs
    )
    if weighted:
        outputs = [replace(o, aggregation=None) for o in outputs]
    system = replace(system, outputs=tuple(outputs))

    def first(attribute: str) -> str | None:
        for b in system.rule_blocks:
            if getattr(b, attribute) is not None:
                return getattr(b, attribute)
        return None

    conjunction, disjunction = first("conjunction"), first("disjunction")
    implication = None if weighted else first("implication")
    single = len(system.rule_blocks) == 1
    blocks = tuple(
        replace(
            b,
            name="" if single else b.name,
            conjunction=conjunction,
            disjunction=disjunction,
            implication=implication,
            rules=tuple(_fis_rule(system, r) for r in b.rules),
        )
        for b in system.rule_blocks
    )
    return replace(system, rule_blocks=blocks)


def _fis_rule(system: ir.FuzzySystem, rule: ir.Rule) -> ir.Rule:
    kind, operands = flat_connective(rule.antecedent)
    if kind == "mixed":
        return rule  # not expressible in FIS: left as it is (the writer refuses it)
    propositions = []
    for operand in operands:
        if isinstance(operand, ir.Not) and isinstance(operand.operand, ir.Proposition):
            inner = operand.operand
            hedges = inner.hedges[1:] if inner.hedges[:1] == ("not",) else ("not", *inner.hedges)
            operand = replace(inner, hedges=hedges)
        propositions.append(operand)
    order = {v.name: i for i, v in enumerate(system.inputs)}
    propositions.sort(key=lambda p: order.get(getattr(p, "variable", ""), len(order)))
    outputs = {v.name: i for i, v in enumerate(system.outputs)}
    consequents = tuple(sorted(rule.consequents, key=lambda p: outputs.get(p.variable, 0)))
    return replace(
        rule,
        name=None,
        antecedent=chain(kind or "and", propositions),
        consequents=consequents,
    )
