"""Export then import gives back the same system, for reference files and generated systems.

Equality is IR equality after `fuzzc.interop.normalize.canonical`, which applies exactly what a
format canonicalises (see docs/interchange.md). Where a format cannot express a construct, the
writer must refuse with a FuzzcError; no other exception and no silent loss is allowed.
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.errors import FuzzcError
from fuzzc.interop import fcl, fis
from fuzzc.interop.common import flat_connective
from fuzzc.interop.fis import HEDGE_CODES
from fuzzc.interop.normalize import canonical
from tests.fuzzc.strategies import systems

MODULES = {"fis": fis, "fcl": fcl}

# Reference files that cannot be read, and why (the conformance table says the same).
UNREADABLE = {
    "Laundry.fis": "no antecedent",  # fuzzylite dropped antecedents on output variables
    "SimpleDimmerChained.fis": "no antecedent",
    "SimpleDimmerInverse.fis": "no antecedent",
    "sltbu.fis": "expected numbers",  # MATLAB expression `-pi/4` in a Range
}
# Reference files whose systems the same format cannot write back, and the construct named.
UNWRITABLE = {"approximation.fis": "Function term"}


def cpp_files(reference: Path, suffix: str) -> list[Path]:
    return sorted((reference / "fuzzylite-cpp").rglob(f"*.{suffix}"))


@pytest.mark.parametrize("fmt", ["fis", "fcl"])
def test_every_reference_file_round_trips(reference_dir: Path, fmt: str) -> None:
    module = MODULES[fmt]
    files = cpp_files(reference_dir, fmt)
    assert len(files) >= 39
    round_tripped = 0
    for path in files:
        text = path.read_text()
        if path.name in UNREADABLE:
            with pytest.raises(FuzzcError, match=UNREADABLE[path.name]):
                module.read(text, str(path))
            continue
        system = module.read(text, str(path))
        if path.name in UNWRITABLE:
            with pytest.raises(FuzzcError, match=UNWRITABLE[path.name]):
                module.write(system)
            continue
        again = module.read(module.write(system), "again." + fmt)
        assert again == system, path
        round_tripped += 1
    assert round_tripped >= 36  # 39 .fcl, 72 .fis files; at most 6 skipped with a reason


def test_fis_and_fcl_of_one_system_agree(reference_dir: Path) -> None:
    """fuzzylite wrote each system as both .fis and .fcl: the same terms come out of both."""
    for fis_path in cpp_files(reference_dir, "fis"):
        fcl_path = fis_path.with_suffix(".fcl")
        if not fcl_path.exists() or fis_path.name in UNREADABLE:
            continue
        a = fis.read(fis_path.read_text(), str(fis_path))
        b = fcl.read(fcl_path.read_text(), str(fcl_path))
        assert [v.name for v in a.inputs] == [v.name for v in b.inputs], fis_path
        for va, vb in zip((*a.inputs, *a.outputs), (*b.inputs, *b.outputs), strict=True):
            assert (va.minimum, va.maximum) == (vb.minimum, vb.maximum), fis_path
            for ta, tb in zip(va.terms, vb.terms, strict=True):
                assert (ta.kind, ta.params) == (tb.kind, tb.params), (fis_path, ta, tb)


@pytest.mark.skipif(
    importlib.util.find_spec("fuzzc.interop.fll") is None,
    reason="fuzzc.interop.fll not written yet",
)
@pytest.mark.parametrize("fmt", ["fis", "fcl"])
def test_fll_reference_systems_round_trip(reference_dir: Path, fmt: str) -> None:
    from fuzzc.interop import load

    module = MODULES[fmt]
    written = 0
    for path in sorted((reference_dir / "fuzzylite").rglob("*.fll")):
        try:
            system = load(path)
        except FuzzcError:
            continue  # what FLL itself refuses (juggler repeats term names) is fll.py's business
        try:
            text = module.write(system)
        except FuzzcError as refusal:
            assert "cannot express" in refusal.message, (path, refusal)
            continue
        assert canonical(module.read(text, "x." + fmt), fmt) == canonical(system, fmt), path
        written += 1
    assert written >= 40


@pytest.mark.skipif(
    importlib.util.find_spec("fuzzc.interop.fll") is None,
    reason="fuzzc.interop.fll not written yet",
)
@pytest.mark.parametrize("fmt", ["fis", "fcl"])
def test_exported_reference_systems_give_the_reference_numbers(
    reference_dir: Path, fmt: str
) -> None:
    """What the canonical form changes changes no output: exported files still conform."""
    from fuzzc.interop import load
    from fuzzc.interop.conform import conform_file

    module = MODULES[fmt]
    root = reference_dir / "fuzzylite"
    checked = 0
    for path in sorted(root.rglob("*.fll")):
        try:
            text = module.write(load(path))
        except FuzzcError:
            continue  # refused: tested above
        result = conform_file(
            path,
            path.with_suffix(".fld"),
            max_rows=16,
            label=path.relative_to(root).as_posix(),
            load=lambda _, text=text: module.read(text, "exported." + fmt),
        )
        assert result.passed, (path, result.note)
        checked += 1
    assert checked >= 54


# ------------------------------------------------------------------------- generated systems


def expressible(system: ir.FuzzySystem, fmt: str) -> ir.FuzzySystem:
    """The system with what `fmt` cannot express taken out (each removal is a writer refusal,
    tested on its own in test_fis.py / test_fcl.py)."""
    outputs = []
    for o in system.outputs:
        d = o.defuzzifier
        if d is not None and d.kind in ir.INTEGRAL_DEFUZZIFIERS:
            d = ir.Defuzzifier(d.kind)
        elif d is not None:
            d = replace(d, ts_type=None)
        terms = o.terms
        if fmt == "fis":
            terms = tuple(
                ir.Term(t.name, "constant", (0.5,)) if t.kind == "function" else t for t in terms
            )
        outputs.append(replace(o, defuzzifier=d, terms=terms))
    blocks = []
    for b in system.rule_blocks:
        rules = tuple(replace(r, enabled=True) for r in b.rules)
        enabled = b.enabled or fmt == "fis"  # FIS has no place for a disabled block
        blocks.append(
            replace(b, rules=rules, enabled=enabled, activation=ir.Activation(), role=None,
                    fusion=None)
        )  # fmt: skip
    system = replace(system, outputs=tuple(outputs), rule_blocks=tuple(blocks), safety=())
    return fis_expressible(system) if fmt == "fis" else system


def fis_expressible(system: ir.FuzzySystem) -> ir.FuzzySystem:
    codable = {names for _, names in HEDGE_CODES}

    def hedges(p: ir.Proposition) -> ir.Proposition:
        rest = p.hedges[1:] if p.hedges[:1] == ("not",) else p.hedges
        if p.term is None:
            return replace(p, hedges=("any",))
        if rest and rest not in codable:
            rest = ()
        return replace(p, hedges=(*p.hedges[:1], *rest) if p.hedges[:1] == ("not",) else rest)

    def rule(r: ir.Rule) -> ir.Rule:
        kind, _ = flat_connective(r.antecedent)
        seen: dict[str, ir.Proposition] = {}
        for p in ir.propositions(r.antecedent):
            seen.setdefault(p.variable, hedges(p))
        operands = list(seen.values())
        antecedent = operands[0]
        for p in operands[1:]:
            antecedent = ir.Or(antecedent, p) if kind == "or" else ir.And(antecedent, p)
        return replace(
            r, antecedent=antecedent, consequents=tuple(hedges(c) for c in r.consequents)
        )

    integral = [o for o in system.outputs if o.defuzzifier.kind in ir.INTEGRAL_DEFUZZIFIERS]
    outputs = []
    for o in system.outputs:
        if integral:  # Mamdani or hybrid: one aggregation, one integral defuzzifier
            d = integral[0].defuzzifier if o in integral else ir.Defuzzifier("weighted_average")
            outputs.append(
                replace(o, aggregation=integral[0].aggregation or "maximum", defuzzifier=d)
            )
        else:  # Sugeno: one weighted defuzzifier, no aggregation
            outputs.append(replace(o, aggregation=None, defuzzifier=system.outputs[0].defuzzifier))
    first = system.rule_blocks[0]
    blocks = tuple(
        replace(
            b,
            conjunction=first.conjunction,
            disjunction=first.disjunction,
            implication=first.implication,
            rules=tuple(rule(r) for r in b.rules),
        )
        for b in system.rule_blocks
    )
    return replace(system, outputs=tuple(outputs), rule_blocks=blocks)


def reads_a_function_name(system: ir.FuzzySystem) -> bool:
    """A formula that reads a variable named like a formula function (`ge`): fuzzylite would
    take it for the function, so the FLL and FCL writers refuse it."""
    from fuzzc.language.formula import parse_formula, shadowed_names

    return any(
        t.kind == "function" and shadowed_names(parse_formula(t.formula or "0"))
        for v in system.outputs
        for t in v.terms
    )


def no_fcl_keywords(system: ir.FuzzySystem) -> bool:
    names = [system.name, *(b.name for b in system.rule_blocks)]
    for v in (*system.inputs, *system.outputs):
        names += [v.name, *(t.name for t in v.terms)]
    names += [r.name for _, r in system.rules() if r.name]
    return not any(n.upper() in fcl._RESERVED for n in names)


@settings(max_examples=40)
@given(systems(max_inputs=3, max_outputs=2, max_rules=4), st.sampled_from(["fis", "fcl"]))
def test_generated_systems_round_trip(system: ir.FuzzySystem, fmt: str) -> None:
    module = MODULES[fmt]
    system = expressible(system, fmt)
    if fmt == "fcl":
        assume(no_fcl_keywords(system) and not reads_a_function_name(system))
    again = module.read(module.write(system), "generated." + fmt)
    assert canonical(again, fmt) == canonical(system, fmt)
    # and a second trip changes nothing at all
    assert module.read(module.write(again), "again." + fmt) == again


@settings(max_examples=25)
@given(systems(max_inputs=2, max_outputs=2, max_rules=3, exotic_names=True))
def test_fis_keeps_any_name(system: ir.FuzzySystem) -> None:
    """FIS quotes its names: keywords, spaces and other scripts survive (FCL refuses them)."""
    system = expressible(system, "fis")
    assert canonical(fis.read(fis.write(system)), "fis") == canonical(system, "fis")


@settings(max_examples=40)
@given(
    systems(max_inputs=3, max_outputs=2, max_rules=4, exotic_names=True),
    st.sampled_from(["fis", "fcl"]),
)
def test_writers_refuse_or_round_trip_anything(system: ir.FuzzySystem, fmt: str) -> None:
    """Unfiltered systems: a writer either refuses with a FuzzcError or the trip is faithful."""
    module = MODULES[fmt]
    try:
        text = module.write(system)
    except FuzzcError as refusal:
        assert "cannot express" in refusal.message
        return
    assert canonical(module.read(text, "x." + fmt), fmt) == canonical(system, fmt)
