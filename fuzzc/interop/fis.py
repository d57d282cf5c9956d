"""MATLAB Fuzzy Logic Toolbox `.fis` files (and their Octave and fuzzylite dialects): read, write.

The format is INI-like: `[System]` holds the operators of the whole system, `[InputN]` and
`[OutputN]` the variables with `MFk='name':'type',[params]`, and `[Rules]` one line per rule of
term indices: `1 2, 3 (1) : 1` reads "input 1 is its term 1 and input 2 is its term 2, then output
1 is its term 3, weight 1, connective AND" (0 = variable absent, negative = NOT, 2 = OR).

Choices (documented in docs/interchange.md):
- Parameters are reordered from MATLAB's order to fuzzylite's (`gaussmf [sigma c]` ->
  `gaussian(c, sigma)`); fuzzylite's own names (`rampmf`, `concavemf`, ...) are read and written
  for shapes MATLAB lacks, and a trailing parameter is fuzzylite's term height.
- Hedges use fuzzylite's and Octave's fractional codes (`1.2` = very term 1, `-2.3` = not
  extremely term 2); `# RuleBlock name` comments split the rules into blocks, as fuzzylite writes.
- Sugeno systems combine rules by weighted average: no aggregation, no implication.
- Integral defuzzifiers use fuzzylite's 1000 midpoints unless `samples` asks for MATLAB's
  `evalfis` sampling (`samples=101`: 101 points including both ends of the range).
- An absent `Default` is NaN (fuzzylite's reading; MATLAB's evalfis returns the middle of the
  range when no rule fires, which a .fis file cannot state).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from fuzzc import ir
from fuzzc.errors import Diagnostic, FuzzcError, suggest
from fuzzc.interop.common import (
    chain,
    flat_connective,
    fmt_number,
    inferred_ts_type,
    is_takagi_sugeno,
    name_from_file,
    parse_number,
    refuse,
    unique_names,
)
from fuzzc.language.matlab_terms import MATLAB_MFS

# ------------------------------------------------------------------------------ vocabularies

# MATLAB (or fuzzylite) mf name -> (fuzzc kind, index of each fuzzc parameter in the FIS list).
# None as the order means "same order, any count" (discrete points, linear coefficients).
MF_TO_KIND: dict[str, tuple[str, tuple[int, ...] | None]] = {
    **MATLAB_MFS,  # trimf, gaussmf [sigma c], ...: fuzzc/language/matlab_terms.py
    # fuzzylite's dialect (its FisExporter), for shapes MATLAB does not have
    "rampmf": ("ramp", (0, 1)),
    "rectmf": ("rectangle", (0, 1)),
    "concavemf": ("concave", (0, 1)),
    "cosinemf": ("cosine", (0, 1)),
    "spikemf": ("spike", (0, 1)),
    "binarymf": ("binary", (0, 1)),
    "discretemf": ("discrete", None),
    # fuzzc's extension of that dialect for pyfuzzylite 8's newer shapes, named the same way
    "arcmf": ("arc", (0, 1)),
    "semiellipsemf": ("semi_ellipse", (0, 1)),
}
FUNCTION_MF = "function"  # fuzzylite's dialect: 'name':'function',[formula]; read, never written

KIND_TO_MF: dict[str, str] = {
    kind: mf for mf, (kind, _) in MF_TO_KIND.items() if mf not in ("linzmf", "linsmf")
}

TNORM_NAMES = {
    "min": "minimum",
    "prod": "algebraic_product",
    "bounded_difference": "bounded_difference",
    "drastic_product": "drastic_product",
    "einstein_product": "einstein_product",
    "hamacher_product": "hamacher_product",
    "nilpotent_minimum": "nilpotent_minimum",
    # Octave's fuzzy-logic-toolkit names
    "algebraic_product": "algebraic_product",
}
SNORM_NAMES = {
    "max": "maximum",
    "probor": "algebraic_sum",
    "sum": "unbounded_sum",
    "bounded_sum": "bounded_sum",
    "normalized_sum": "normalized_sum",
    "drastic_sum": "drastic_sum",
    "einstein_sum": "einstein_sum",
    "hamacher_sum": "hamacher_sum",
    "nilpotent_maximum": "nilpotent_maximum",
    "algebraic_sum": "algebraic_sum",
}
DEFUZZIFIER_NAMES = {
    "centroid": "centroid",
    "bisector": "bisector",
    "mom": "mean_of_maximum",
    "som": "smallest_of_maximum",
    "lom": "largest_of_maximum",
    "wtaver": "weighted_average",
    "wtsum": "weighted_sum",
}
TNORM_TO_FIS = {v: k for k, v in TNORM_NAMES.items() if k != "algebraic_product"}
SNORM_TO_FIS = {v: k for k, v in SNORM_NAMES.items() if k != "algebraic_sum"}
DEFUZZIFIER_TO_FIS = {v: k for k, v in DEFUZZIFIER_NAMES.items()}

# MATLAB's defaults where a [System] key is absent.
MAMDANI_DEFAULTS = {
    "AndMethod": "min",
    "OrMethod": "max",
    "ImpMethod": "min",
    "AggMethod": "max",
    "DefuzzMethod": "centroid",
}
SUGENO_DEFAULTS = {
    "AndMethod": "prod",
    "OrMethod": "probor",
    "ImpMethod": "prod",
    "AggMethod": "sum",
    "DefuzzMethod": "wtaver",
}
SYSTEM_TYPES = ("mamdani", "sugeno", "tsukamoto", "inverse tsukamoto", "hybrid", "larsen")

# Fractional parts of a rule's term code that stand for hedges (fuzzylite's and Octave's codes).
HEDGE_CODES: tuple[tuple[float, tuple[str, ...]], ...] = (
    (0.01, ("seldom",)),
    (0.05, ("somewhat",)),
    (0.2, ("very",)),
    (0.3, ("extremely",)),
    (0.4, ("very", "very")),
    (0.99, ("any",)),
)

MATLAB_SAMPLES = 101  # evalfis' default NumSamplePoints

# ------------------------------------------------------------------------------------ reader


@dataclass
class _Value:
    text: str
    span: ir.Span


@dataclass
class _Section:
    header: str
    span: ir.Span
    keys: dict[str, _Value] = field(default_factory=dict)
    mfs: list[tuple[int, _Value]] = field(default_factory=list)
    # [Rules]: (block name or None, line text, span) in file order
    lines: list[tuple[str | None, _Value]] = field(default_factory=list)


_SECTION = re.compile(r"\[(System|Input(\d+)|Output(\d+)|Rules)\]$")
_MF_KEY = re.compile(r"MF(\d+)$")
_BLOCK_COMMENT = re.compile(r"#\s*RuleBlock\s*(.*)$")


class _Reader:
    def __init__(
        self, text: str, file: str, samples: int | None, notes: list[Diagnostic] | None
    ) -> None:
        self.text = text
        self.file = file
        self.samples = samples
        self.notes = notes

    def note(self, message: str, span: ir.Span | None, hint: str | None = None) -> None:
        if self.notes is not None:
            self.notes.append(Diagnostic("warning", message, span, hint))

    def error(self, message: str, span: ir.Span | None, hint: str | None = None) -> FuzzcError:
        return FuzzcError(message, span, hint, source=self.text)

    def span(self, line: int, start: int, end: int) -> ir.Span:
        return ir.Span(self.file, line, start + 1, line, end + 1)

    # -- lexical ------------------------------------------------------------------------------
    def sections(self) -> list[_Section]:
        sections: list[_Section] = []
        block: str | None = None
        for number, raw in enumerate(self.text.splitlines(), start=1):
            stripped = raw.strip()
            if not stripped or stripped.startswith("%"):
                continue
            if sections and sections[-1].header == "Rules":
                marker = _BLOCK_COMMENT.match(stripped)
                if marker:  # fuzzylite's "# RuleBlock name" between the rules of two blocks
                    block = marker.group(1).strip()
                    continue
            line = _strip_comment(raw)
            if not line.strip():
                continue
            start = len(line) - len(line.lstrip())
            content = line.strip()
            header = _SECTION.match(content)
            if header:
                sections.append(_Section(header.group(1), self.span(number, start, len(line))))
                block = None
                continue
            if not sections:
                raise self.error(
                    "expected a section header such as [System] before this line",
                    self.span(number, start, len(line)),
                )
            section = sections[-1]
            if section.header == "Rules":
                section.lines.append((block, _Value(content, self.span(number, start, len(line)))))
                continue
            if "=" not in content:
                raise self.error(
                    "expected 'Key=value'", self.span(number, start, len(line)), "e.g. Name='x'"
                )
            key, _, value = line.partition("=")
            value_start = len(key) + 1 + (len(value) - len(value.lstrip()))
            entry = _Value(value.strip(), self.span(number, value_start, len(line.rstrip())))
            key = key.strip()
            mf = _MF_KEY.match(key)
            if mf:
                section.mfs.append((int(mf.group(1)), entry))
            else:
                section.keys[key] = entry
        return sections

    # -- values -------------------------------------------------------------------------------
    def string(self, value: _Value) -> str:
        text = value.text
        if len(text) >= 2 and text[0] == text[-1] == "'":
            return text[1:-1]
        return text

    def number(self, value: _Value) -> float:
        try:
            return parse_number(value.text.strip("'"))
        except ValueError:
            raise self.error(f"expected a number, found {value.text!r}", value.span) from None

    def numbers(self, text: str, span: ir.Span) -> list[float]:
        try:
            return [parse_number(t) for t in text.replace(",", " ").split()]
        except ValueError:
            raise self.error(f"expected numbers, found {text!r}", span) from None

    def range(self, value: _Value) -> tuple[float, float]:
        text = value.text.strip()
        if not (text.startswith("[") and text.endswith("]")):
            raise self.error(f"expected a range '[min max]', found {text!r}", value.span)
        bounds = self.numbers(text[1:-1], value.span)
        if len(bounds) != 2:
            raise self.error(f"expected a range '[min max]', found {text!r}", value.span)
        return bounds[0], bounds[1]

    def method(self, value: _Value, names: dict[str, str], what: str) -> str | None:
        name = self.string(value).strip()
        if name in ("", "none"):
            return None
        if name not in names:
            raise self.error(
                f"unknown {what} {name!r}",
                value.span,
                suggest(name, names) or f"fuzzc knows: {', '.join(sorted(names))}",
            )
        return names[name]

    # -- the system ---------------------------------------------------------------------------
    def read(self) -> ir.FuzzySystem:
        sections = self.sections()
        systems = [s for s in sections if s.header == "System"]
        if not systems:
            raise self.error("no [System] section: not a FIS file", ir.Span(self.file, 1, 1))
        system = systems[0]
        keys = system.keys
        type_value = keys.get("Type")
        fis_type = self.string(type_value).strip().lower() if type_value else "mamdani"
        if fis_type not in SYSTEM_TYPES:
            raise self.error(
                f"unknown system type {fis_type!r}",
                type_value.span if type_value else system.span,
                "expected mamdani or sugeno",
            )
        defaults = SUGENO_DEFAULTS if fis_type == "sugeno" else MAMDANI_DEFAULTS
        if "TypeReductionMethod" in keys:
            raise self.error(
                "type-2 fuzzy systems are not supported",
                keys["TypeReductionMethod"].span,
                "fuzzc reads type-1 FIS files (MATLAB's mamfis and sugfis)",
            )

        def method(key: str, names: dict[str, str], what: str) -> str | None:
            value = keys.get(key)
            if value is None:
                return names[defaults[key]]
            return self.method(value, names, what)

        conjunction = method("AndMethod", TNORM_NAMES, "AndMethod (t-norm)")
        disjunction = method("OrMethod", SNORM_NAMES, "OrMethod (s-norm)")
        implication = method("ImpMethod", TNORM_NAMES, "ImpMethod (t-norm)")
        aggregation = method("AggMethod", SNORM_NAMES, "AggMethod (s-norm)")
        defuzz_value = keys.get("DefuzzMethod")
        defuzzifier = method("DefuzzMethod", DEFUZZIFIER_NAMES, "DefuzzMethod")
        weighted_system = fis_type in ("sugeno", "tsukamoto", "inverse tsukamoto")
        if weighted_system:
            # MATLAB's Sugeno output is the weighted average over rules: each rule's level is
            # weighted by its own firing strength, nothing is aggregated or implied.
            aggregation = implication = None
            if defuzzifier not in ("weighted_average", "weighted_sum"):
                raise self.error(
                    f"a {fis_type} system needs DefuzzMethod 'wtaver' or 'wtsum'",
                    defuzz_value.span if defuzz_value else system.span,
                )

        name_value = keys.get("Name")
        name = self.string(name_value).strip() if name_value else ""
        input_sections = _numbered(sections, "Input")
        output_sections = _numbered(sections, "Output")
        inputs = [self.input(s) for s in input_sections]
        outputs = [
            self.output(s, len(inputs), fis_type, aggregation, defuzzifier) for s in output_sections
        ]
        self.distinct_names([*input_sections, *output_sections], [*inputs, *outputs])
        rules_sections = [s for s in sections if s.header == "Rules"]
        self.check_count(system, "NumInputs", len(inputs), "[Input] sections")
        self.check_count(system, "NumOutputs", len(outputs), "[Output] sections")
        self.check_count(
            system, "NumRules", sum(len(s.lines) for s in rules_sections), "rules in [Rules]"
        )
        blocks = self.rule_blocks(
            rules_sections, inputs, outputs, conjunction, disjunction, implication
        )
        return ir.FuzzySystem(
            name=name or name_from_file(self.file),
            inputs=tuple(inputs),
            outputs=tuple(outputs),
            rule_blocks=tuple(blocks),
            span=system.span,
        )

    def check_count(self, section: _Section, key: str, found: int, what: str) -> None:
        """MATLAB writes NumInputs, NumMFs, ... beside what it lists; fuzzc reads what is
        listed, and says so when a count disagrees (a file edited by hand, or cut short)."""
        value = section.keys.get(key)
        if value is None:
            return
        try:
            stated = parse_number(value.text.strip("'"))
        except ValueError:
            self.note(f"{key}={value.text} is not a count; ignored", value.span)
            return
        if stated != found:
            self.note(
                f"{key}={fmt_number(stated)} but the file has {found} {what}; read the {found}",
                value.span,
            )

    def distinct_names(self, sections: list[_Section], variables: list[ir.Variable]) -> None:
        """Two variables of one name would be one in rules by name: an error naming both."""
        seen: dict[str, _Section] = {}
        for section, variable in zip(sections, variables, strict=True):
            first = seen.get(variable.name)
            if first is not None:
                raise self.error(
                    f"[{section.header}] and [{first.header}] are both named {variable.name!r}",
                    section.keys["Name"].span,
                    "rename one: fuzzc refers to variables by name",
                )
            seen[variable.name] = section

    def variable_common(
        self, section: _Section, inputs: int
    ) -> tuple[str, float, float, tuple[ir.Term, ...], bool]:
        keys = section.keys
        if "Name" not in keys:
            raise self.error(f"[{section.header}] has no Name", section.span)
        name = self.string(keys["Name"]).strip() or section.header.lower()
        if "Range" not in keys:
            raise self.error(f"[{section.header}] ({name}) has no Range", section.span)
        lo, hi = self.range(keys["Range"])
        mfs = sorted(section.mfs, key=lambda m: m[0])
        self.check_count(section, "NumMFs", len(mfs), f"MF entries in [{section.header}]")
        terms = [self.term(value, inputs) for _, value in mfs]
        names = unique_names([t.name for t in terms])
        terms = [
            ir.Term(n, t.kind, t.params, t.height, t.formula, span=t.span)
            for n, t in zip(names, terms, strict=True)
        ]
        enabled = True
        if "Enabled" in keys:
            enabled = self.number(keys["Enabled"]) == 1.0
        return name, lo, hi, tuple(terms), enabled

    def input(self, section: _Section) -> ir.InputVariable:
        name, lo, hi, terms, enabled = self.variable_common(section, 0)
        lock = self.flag(section, "LockRange")
        return ir.InputVariable(
            name, lo, hi, terms, enabled=enabled, lock_range=lock, span=section.span
        )

    def flag(self, section: _Section, key: str) -> bool:
        return key in section.keys and self.number(section.keys[key]) == 1.0

    def output(
        self,
        section: _Section,
        inputs: int,
        fis_type: str,
        aggregation: str | None,
        defuzzifier: str | None,
    ) -> ir.OutputVariable:
        name, lo, hi, terms, enabled = self.variable_common(section, inputs)
        variable = ir.OutputVariable(name, lo, hi, terms)
        kind = defuzzifier or "centroid"
        if kind in ir.INTEGRAL_DEFUZZIFIERS and is_takagi_sugeno(variable):
            # fuzzylite writes a hybrid system's one DefuzzMethod for all outputs; constant and
            # linear terms cannot be integrated, so such an output is a weighted average.
            kind = "weighted_average"
        if kind in ir.WEIGHTED_DEFUZZIFIERS:
            ts_type = {"tsukamoto": "tsukamoto", "inverse tsukamoto": "inverse_tsukamoto"}.get(
                fis_type, inferred_ts_type(variable)
            )
            defuzz = ir.Defuzzifier(kind, ts_type=ts_type)
        elif self.samples is not None:
            defuzz = ir.Defuzzifier(kind, resolution=self.samples, sampling="linspace")
        else:
            defuzz = ir.Defuzzifier(kind)
        default = self.number(section.keys["Default"]) if "Default" in section.keys else ir.NAN
        return ir.OutputVariable(
            name,
            lo,
            hi,
            terms,
            enabled=enabled,
            aggregation=aggregation,
            defuzzifier=defuzz,
            default=default,
            lock_previous=self.flag(section, "LockPrevious"),
            lock_range=self.flag(section, "LockRange"),
            span=section.span,
        )

    def term(self, value: _Value, inputs: int) -> ir.Term:
        """One `MFk=` entry; `inputs` is the system's input count (a linear term's arity)."""
        match = re.match(r"'([^']*)'\s*:\s*'([^']*)'\s*,\s*\[(.*)\]\s*$", value.text)
        if not match:
            raise self.error(
                f"expected a membership function 'name':'type',[params], found {value.text!r}",
                value.span,
            )
        name, mf, params_text = match.group(1), match.group(2).strip(), match.group(3)
        name = name.strip() or "unnamed"
        if mf == FUNCTION_MF:
            return ir.Term(name, "function", formula=params_text.strip(), span=value.span)
        if mf not in MF_TO_KIND:
            raise self.error(
                f"unknown membership function type {mf!r}",
                value.span,
                suggest(mf, MF_TO_KIND)
                or "custom MATLAB functions (.m files) cannot be imported; "
                f"fuzzc knows: {', '.join(sorted(MF_TO_KIND))}",
            )
        kind, order = MF_TO_KIND[mf]
        params = self.numbers(params_text, value.span)
        height = 1.0
        expected = len(order) if order is not None else (inputs + 1 if kind == "linear" else None)
        if expected is not None and len(params) > expected:
            extra = params[expected:]
            if all(p == 0.0 for p in extra):
                # MATLAB stored all parameters in one zero-padded matrix; old files show it
                params = params[:expected]
            elif len(extra) == 1 and kind != "linear":
                height = params.pop()  # fuzzylite's trailing height
        if expected is not None and len(params) != expected:
            raise self.error(f"{mf} takes {expected} parameters, found {len(params)}", value.span)
        if order is not None:
            params = [params[i] for i in order]
        elif kind == "discrete" and len(params) % 2:
            height = params.pop()  # x y pairs, then fuzzylite's height
        return ir.Term(name, kind, tuple(params), height, span=value.span)

    # -- rules --------------------------------------------------------------------------------
    def rule_blocks(
        self,
        sections: list[_Section],
        inputs: list[ir.InputVariable],
        outputs: list[ir.OutputVariable],
        conjunction: str | None,
        disjunction: str | None,
        implication: str | None,
    ) -> list[ir.RuleBlock]:
        grouped: dict[str | None, list[ir.Rule]] = {}
        spans: dict[str | None, ir.Span] = {}
        for section in sections:
            for block, line in section.lines:
                grouped.setdefault(block, []).append(self.rule(line, inputs, outputs))
                spans.setdefault(block, line.span)
        if not grouped:
            grouped[None] = []
        return [
            ir.RuleBlock(
                name=block or "",
                rules=tuple(rules),
                conjunction=conjunction,
                disjunction=disjunction,
                implication=implication,
                span=spans.get(block),
            )
            for block, rules in grouped.items()
        ]

    def rule(
        self, line: _Value, inputs: list[ir.InputVariable], outputs: list[ir.OutputVariable]
    ) -> ir.Rule:
        match = re.match(r"([^,]*),([^(:]*)(?:\(([^)]*)\))?\s*:\s*(\S+)\s*$", line.text)
        if not match:
            raise self.error(
                "expected a rule 'input codes, output codes (weight) : connective'",
                line.span,
                "e.g. 1 2, 3 (1) : 1",
            )
        input_codes = self.numbers(match.group(1), line.span)
        output_codes = self.numbers(match.group(2), line.span)
        weight = 1.0
        if match.group(3):
            weights = self.numbers(match.group(3), line.span)
            if len(weights) != 1:
                raise self.error(f"expected one weight in (...), found {match.group(3)!r}",
                                 line.span)  # fmt: skip
            weight = weights[0]
        connective = match.group(4)
        if len(input_codes) != len(inputs):
            raise self.error(
                f"rule has {len(input_codes)} input codes for {len(inputs)} inputs", line.span
            )
        if len(output_codes) != len(outputs):
            raise self.error(
                f"rule has {len(output_codes)} output codes for {len(outputs)} outputs", line.span
            )
        if connective not in ("1", "2", "1.0", "2.0"):
            raise self.error(
                f"unknown connective {connective!r}", line.span, "1 means AND, 2 means OR"
            )
        antecedent = [
            self.proposition(code, v, line.span)
            for code, v in zip(input_codes, inputs, strict=True)
            if code != 0
        ]
        consequents = [
            self.proposition(code, v, line.span)
            for code, v in zip(output_codes, outputs, strict=True)
            if code != 0
        ]
        if not antecedent:
            raise self.error(
                "rule has no antecedent (every input code is 0)",
                line.span,
                "fuzzylite writes rules over output variables this way; FIS cannot chain outputs",
            )
        if not consequents:
            raise self.error("rule has no consequent (every output code is 0)", line.span)
        kind = "and" if connective.startswith("1") else "or"
        return ir.Rule(chain(kind, list(antecedent)), tuple(consequents), weight, span=line.span)

    def proposition(self, code: float, variable: ir.Variable, span: ir.Span) -> ir.Proposition:
        if not math.isfinite(code):
            raise self.error(f"term code {code:g} is not a term index", span)
        magnitude = abs(code)
        index = math.floor(magnitude + 1e-9)
        fraction = magnitude - index
        hedges: tuple[str, ...] = ()
        if fraction > 1e-6:
            for value, names in HEDGE_CODES:
                if abs(fraction - value) < 1e-6:
                    hedges = names
                    break
            else:
                raise self.error(
                    f"no hedge has the code {fraction:g} (term code {code:g})",
                    span,
                    "fuzzylite's codes: .01 seldom, .05 somewhat, .2 very, .3 extremely, "
                    ".4 very very, .99 any",
                )
        if code < 0:
            hedges = ("not", *hedges)
        if hedges[-1:] == ("any",):
            return ir.Proposition(variable.name, None, hedges, span=span)
        if not 1 <= index <= len(variable.terms):
            raise self.error(
                f"term code {code:g} is out of range: {variable.name!r} has "
                f"{len(variable.terms)} terms",
                span,
            )
        return ir.Proposition(variable.name, variable.terms[index - 1].name, hedges, span=span)


def _strip_comment(line: str) -> str:
    """The line without a trailing `#`, `//` or `%` comment (outside quotes and brackets)."""
    quoted, depth = False, 0
    for i, char in enumerate(line):
        if char == "'":
            quoted = not quoted
        elif quoted:
            continue
        elif char == "[":
            depth += 1
        elif char == "]":
            depth -= 1
        elif depth == 0 and (char in "#%" or line.startswith("//", i)):
            return line[:i]
    return line


def _numbered(sections: list[_Section], kind: str) -> list[_Section]:
    found = [s for s in sections if s.header.startswith(kind)]
    return sorted(found, key=lambda s: int(s.header[len(kind) :]))


def read(
    text: str,
    file: str = "<string>",
    samples: int | None = None,
    notes: list[Diagnostic] | None = None,
) -> ir.FuzzySystem:
    """A .fis file as IR. `samples` gives integral defuzzifiers MATLAB's linspace sampling;
    `notes` collects warnings (NumInputs, NumOutputs, NumRules or NumMFs that disagree with what
    the file lists)."""
    if samples is not None and samples < 2:
        raise FuzzcError(f"samples: need at least 2 points, got {samples}")
    return _Reader(text, file, samples, notes).read()


# ------------------------------------------------------------------------------------ writer

FIS = "FIS"


DIALECTS = ("fuzzylite", "matlab")
# Membership functions MATLAB's Fuzzy Logic Toolbox itself evaluates.
MATLAB_MFS = frozenset((
    "trimf", "trapmf", "gaussmf", "gauss2mf", "gbellmf", "sigmf", "dsigmf", "psigmf", "pimf",
    "smf", "zmf", "linsmf", "linzmf", "constant", "linear",
))  # fmt: skip


def write(system: ir.FuzzySystem, dialect: str = "fuzzylite") -> str:
    """The system as a .fis file; FuzzcError for what FIS cannot express (construct and line).

    `dialect="fuzzylite"` (the default) also writes what fuzzylite's FIS dialect adds to MATLAB's:
    its membership functions (`rampmf`, `concavemf`, ...), term heights, hedge codes, `Default`
    and lock keys, several rule blocks, Tsukamoto and hybrid systems. `dialect="matlab"` refuses
    all of these, so that MATLAB's `readfis` reads the file and `evalfis` computes the same.
    """
    if dialect not in DIALECTS:
        raise FuzzcError(f"unknown FIS dialect {dialect!r}", hint="use fuzzylite or matlab")
    return _Writer(system, dialect == "matlab").write()


class _Writer:
    def __init__(self, system: ir.FuzzySystem, matlab: bool = False) -> None:
        self.system = system
        self.matlab = matlab

    def matlab_refuses(self, construct: str, span: ir.Span | None) -> FuzzcError:
        return refuse(
            "MATLAB's FIS",
            construct,
            span,
            "fuzzylite's FIS dialect has it: export without --matlab",
        )

    def write(self) -> str:
        s = self.system
        if s.safety:
            raise refuse(FIS, "safety constraints", s.safety[0].span)
        self.check_names()
        fis_type = self.system_type()
        if self.matlab and fis_type not in ("mamdani", "sugeno"):
            raise self.matlab_refuses(f"a {fis_type} system", s.span)
        if self.matlab and len(s.rule_blocks) > 1:
            raise self.matlab_refuses("several rule blocks", s.rule_blocks[1].span)
        block = self.operators()
        agg, defuzz = self.output_methods(fis_type)
        implication = self.norm(block, "implication", TNORM_TO_FIS)
        if fis_type not in ("mamdani", "hybrid") and not implication:
            implication = "prod"  # MATLAB's Sugeno default; no reader uses it (nothing is implied)
        lines = [
            "[System]",
            f"Name='{s.name}'",
            f"Type='{fis_type}'",
            "Version=2.0",
            f"NumInputs={len(s.inputs)}",
            f"NumOutputs={len(s.outputs)}",
            f"NumRules={sum(len(b.rules) for b in s.rule_blocks)}",
            f"AndMethod='{self.norm(block, 'conjunction', TNORM_TO_FIS)}'",
            f"OrMethod='{self.norm(block, 'disjunction', SNORM_TO_FIS)}'",
            f"ImpMethod='{implication}'",
            f"AggMethod='{agg}'",
            f"DefuzzMethod='{defuzz}'",
            "",
        ]
        for i, variable in enumerate(s.inputs, start=1):
            lines += [f"[Input{i}]", *self.variable(variable), ""]
        for i, variable in enumerate(s.outputs, start=1):
            lines += [f"[Output{i}]", *self.variable(variable), ""]
        lines.append("[Rules]")
        named_blocks = not self.matlab and (
            len(s.rule_blocks) > 1 or any(b.name for b in s.rule_blocks)
        )
        for rule_block in s.rule_blocks:
            if named_blocks:
                lines.append(f"# RuleBlock {rule_block.name}")
            lines += [self.rule(rule) for rule in rule_block.rules]
        return "\n".join(lines) + "\n"

    def check_names(self) -> None:
        s = self.system
        named = [("system", s.name, s.span)]
        for v in (*s.inputs, *s.outputs):
            named.append(("variable", v.name, v.span))
            named += [("term", t.name, t.span) for t in v.terms]
        named += [("rule block", b.name, b.span) for b in s.rule_blocks]
        for what, name, span in named:
            if "'" in name or "\n" in name or (what == "rule block" and "#" in name):
                raise refuse(FIS, f"the {what} name {name!r}", span, "FIS quotes names with '")

    # -- system-wide settings ----------------------------------------------------------------
    def system_type(self) -> str:
        outputs = self.system.outputs
        weighted = [
            o for o in outputs if o.defuzzifier and o.defuzzifier.kind in ir.WEIGHTED_DEFUZZIFIERS
        ]
        if outputs and len(weighted) == len(outputs):
            ts_types = {self.ts_type(o) for o in weighted}
            if len(ts_types) > 1:
                raise refuse(
                    FIS,
                    "outputs of different weighted types (Takagi-Sugeno and Tsukamoto)",
                    weighted[0].span,
                )
            return {"tsukamoto": "tsukamoto", "inverse_tsukamoto": "inverse tsukamoto"}.get(
                ts_types.pop(), "sugeno"
            )
        if weighted:
            return "hybrid"
        return "mamdani"

    def ts_type(self, output: ir.OutputVariable) -> str:
        declared = output.defuzzifier.ts_type if output.defuzzifier else None
        if declared in (None, "automatic"):
            return inferred_ts_type(output)
        return declared

    def operators(self) -> ir.RuleBlock | None:
        blocks = self.system.rule_blocks
        for block in blocks:
            if block.activation.kind != "general":
                raise refuse(FIS, f"activation {block.activation.kind!r}", block.span)
            if not block.enabled:
                raise refuse(FIS, f"a disabled rule block ({block.name!r})", block.span)
            if block.role or block.fusion:
                raise refuse(FIS, f"the role of rule block {block.name!r}", block.span)
            for rule in block.rules:
                if not rule.enabled:
                    raise refuse(FIS, "a disabled rule", rule.span)
        for attribute in ("conjunction", "disjunction", "implication"):
            values = {getattr(b, attribute) for b in blocks if getattr(b, attribute) is not None}
            if len(values) > 1:
                raise refuse(
                    FIS,
                    f"rule blocks with different {attribute}s ({', '.join(sorted(values))})",
                    blocks[-1].span,
                    "FIS has one AndMethod, OrMethod and ImpMethod for the whole system",
                )
        return blocks[0] if blocks else None

    def norm(self, block: ir.RuleBlock | None, attribute: str, names: dict[str, str]) -> str:
        """The FIS name of the system's one operator `attribute` ('' when no block sets it)."""
        value = None
        for b in self.system.rule_blocks:
            value = value or getattr(b, attribute)
        if value is None:
            return ""
        if value not in names:
            raise refuse(FIS, f"{attribute} {value!r}", block.span if block else None)
        return names[value]

    def output_methods(self, fis_type: str) -> tuple[str, str]:
        outputs = self.system.outputs
        weighted_system = fis_type in ("sugeno", "tsukamoto", "inverse tsukamoto")
        aggregations = {o.aggregation for o in outputs if not weighted_system}
        if weighted_system:
            for o in outputs:
                if o.aggregation is not None:
                    raise refuse(
                        FIS,
                        f"aggregation {o.aggregation!r} of the Sugeno output {o.name!r}",
                        o.span,
                        "a Sugeno FIS averages every rule on its own; set `aggregation none`",
                    )
            aggregation = "sum"
        else:
            if len(aggregations) > 1:
                raise refuse(
                    FIS,
                    "outputs with different aggregations ("
                    + ", ".join(f"{o.name}: {o.aggregation or 'none'}" for o in outputs)
                    + ")",
                    outputs[-1].span,
                    "FIS has one AggMethod for the whole system",
                )
            value = aggregations.pop() if aggregations else "maximum"
            if value is None:
                raise refuse(FIS, "a Mamdani output without aggregation", outputs[0].span)
            if value not in SNORM_TO_FIS:
                raise refuse(FIS, f"aggregation {value!r}", outputs[0].span)
            aggregation = SNORM_TO_FIS[value]
        kinds = set()
        for o in outputs:
            d = o.defuzzifier
            if d is None:
                raise refuse(FIS, f"output {o.name!r} without a defuzzifier", o.span)
            if d.kind in ir.INTEGRAL_DEFUZZIFIERS:
                standard = (d.resolution, d.sampling) in (
                    (1000, "midpoint"),
                    (MATLAB_SAMPLES, "linspace"),
                )
                if not standard:
                    raise refuse(
                        FIS,
                        f"resolution {d.resolution} ({d.sampling}) of output {o.name!r}",
                        o.span,
                        "a .fis file states no resolution: readers use 1000 midpoints "
                        "(fuzzylite) or 101 samples (MATLAB, `--samples 101`)",
                    )
                kinds.add(d.kind)
            elif not weighted_system:
                if d.kind != "weighted_average" or not is_takagi_sugeno(o):
                    raise refuse(
                        FIS,
                        f"defuzzifier {d.kind!r} of output {o.name!r} in a Mamdani system",
                        o.span,
                    )
            else:
                kinds.add(d.kind)
        if len(kinds) > 1:
            raise refuse(
                FIS,
                f"outputs with different defuzzifiers ({', '.join(sorted(kinds))})",
                outputs[-1].span,
                "FIS has one DefuzzMethod for the whole system",
            )
        kind = kinds.pop() if kinds else ("weighted_average" if weighted_system else "centroid")
        return aggregation, DEFUZZIFIER_TO_FIS[kind]

    # -- variables ---------------------------------------------------------------------------
    def variable(self, variable: ir.Variable) -> list[str]:
        lines = [f"Name='{variable.name}'"]
        if self.matlab:
            self.check_matlab_variable(variable)
        if not variable.enabled:
            lines.append("Enabled=0")
        lines += [
            f"Range=[{fmt_number(variable.minimum)} {fmt_number(variable.maximum)}]",
            f"NumMFs={len(variable.terms)}",
        ]
        lines += [f"MF{k}={self.term(t)}" for k, t in enumerate(variable.terms, start=1)]
        # fuzzylite's keys for what MATLAB has no place for; written only when they say something
        if isinstance(variable, ir.OutputVariable):
            if not math.isnan(variable.default):
                lines.append(f"Default={fmt_number(variable.default)}")
            if variable.lock_previous:
                lines.append("LockPrevious=1")
        if variable.lock_range:
            lines.append("LockRange=1")
        return lines

    def check_matlab_variable(self, variable: ir.Variable) -> None:
        if not variable.enabled:
            raise self.matlab_refuses(f"the disabled variable {variable.name!r}", variable.span)
        if variable.lock_range:
            raise self.matlab_refuses(f"clamping {variable.name!r} to its range", variable.span)
        if isinstance(variable, ir.OutputVariable):
            if not math.isnan(variable.default):
                raise self.matlab_refuses(
                    f"the default of {variable.name!r} (MATLAB uses the middle of the range)",
                    variable.span,
                )
            if variable.lock_previous:
                raise self.matlab_refuses(f"keeping the previous {variable.name!r}", variable.span)

    def term(self, term: ir.Term) -> str:
        if self.matlab and term.height != 1.0:
            raise self.matlab_refuses(f"the height of term {term.name!r}", term.span)
        if self.matlab and term.kind == "rectangle":
            a, b = term.params  # the same membership everywhere, in MATLAB's own shape
            return f"'{term.name}':'trapmf',[{' '.join(fmt_number(p) for p in (a, a, b, b))}]"
        if term.kind == "function":
            raise refuse(
                FIS,
                f"the Function term {term.name!r}",
                term.span,
                "MATLAB membership functions take numbers only",
            )
        if term.kind == "ramp" and term.params[0] > term.params[1]:
            mf, params = "linzmf", [term.params[1], term.params[0]]  # falling ramp
        elif term.kind == "ramp":
            mf, params = "linsmf", list(term.params)
        else:
            mf = KIND_TO_MF[term.kind]
            if self.matlab and mf not in MATLAB_MFS:
                raise self.matlab_refuses(f"the {term.kind} term {term.name!r} ({mf})", term.span)
            order = MF_TO_KIND[mf][1]
            params = list(term.params)
            if order is not None:
                # MF_TO_KIND says which FIS position each fuzzc parameter comes from; invert it
                fis_params = [0.0] * len(order)
                for fuzzc_index, fis_index in enumerate(order):
                    fis_params[fis_index] = params[fuzzc_index]
                params = fis_params
        if term.height != 1.0:
            params.append(term.height)  # fuzzylite reads a trailing parameter as the height
        return f"'{term.name}':'{mf}',[{' '.join(fmt_number(p) for p in params)}]"

    # -- rules -------------------------------------------------------------------------------
    def rule(self, rule: ir.Rule) -> str:
        kind, operands = flat_connective(rule.antecedent)
        if kind == "mixed":
            raise refuse(
                FIS,
                "a rule that mixes 'and' with 'or'",
                rule.span,
                "every rule of a FIS file has one connective",
            )
        codes_in = self.codes(operands, self.system.inputs, rule, "antecedent")
        codes_out = self.codes(list(rule.consequents), self.system.outputs, rule, "consequent")
        connective = "2" if kind == "or" else "1"
        return (
            f"{' '.join(codes_in)}, {' '.join(codes_out)} ({fmt_number(rule.weight)}) : "
            f"{connective}"
        )

    def codes(
        self,
        operands: list[ir.Expression],
        variables: tuple[ir.Variable, ...],
        rule: ir.Rule,
        part: str,
    ) -> list[str]:
        codes = {v.name: "0" for v in variables}
        for operand in operands:
            negated = False
            if isinstance(operand, ir.Not) and isinstance(operand.operand, ir.Proposition):
                negated, operand = True, operand.operand
            if not isinstance(operand, ir.Proposition):
                raise refuse(
                    FIS,
                    "NOT around a parenthesised antecedent",
                    rule.span,
                    "FIS negates single propositions only",
                )
            if operand.variable not in codes:
                raise refuse(
                    FIS,
                    f"{'an' if part == 'antecedent' else 'a'} {part} on {operand.variable!r}"
                    + (" (an output used as an input)" if part == "antecedent" else ""),
                    operand.span or rule.span,
                )
            if codes[operand.variable] != "0":
                raise refuse(
                    FIS,
                    f"a rule that names {operand.variable!r} twice",
                    operand.span or rule.span,
                )
            codes[operand.variable] = self.code(operand, variables, negated, rule)
        return list(codes.values())

    def code(
        self,
        proposition: ir.Proposition,
        variables: tuple[ir.Variable, ...],
        negated: bool,
        rule: ir.Rule,
    ) -> str:
        hedges = list(proposition.hedges)
        if hedges[:1] == ["not"]:
            negated = not negated
            hedges = hedges[1:]
        fraction = None
        for value, names in HEDGE_CODES:
            if tuple(hedges) == names:
                fraction = value
        if self.matlab and hedges:
            raise self.matlab_refuses(
                f"the hedges {' '.join(proposition.hedges)!r}", proposition.span or rule.span
            )
        if hedges and fraction is None:
            raise refuse(
                FIS,
                f"the hedges {' '.join(proposition.hedges)!r}",
                proposition.span or rule.span,
                "FIS codes one of: seldom, somewhat, very, extremely, very very, any "
                "(fuzzylite's and Octave's codes), after an optional not",
            )
        variable = next(v for v in variables if v.name == proposition.variable)
        if proposition.term is None:
            index = 0
        else:
            # the last of repeated names, as fuzzylite and the compiler resolve it
            names = [t.name for t in variable.terms]
            index = len(names) - names[::-1].index(proposition.term)
        value = index + (fraction or 0.0)
        text = fmt_number(round(value, 2))
        return f"-{text}" if negated else text
