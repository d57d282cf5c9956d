"""IEC 61131-7 Fuzzy Control Language (`.fcl`), with jFuzzyLogic's and fuzzylite's dialects.

    FUNCTION_BLOCK tipper
    VAR_INPUT service : REAL; END_VAR
    VAR_OUTPUT tip : REAL; END_VAR
    FUZZIFY service RANGE := (0 .. 10); TERM poor := (0, 1) (4, 0); END_FUZZIFY
    DEFUZZIFY tip TERM cheap := trian 0 5 10; METHOD : COG; DEFAULT := 0; END_DEFUZZIFY
    RULEBLOCK No1 AND : MIN; ACT : MIN; ACCU : MAX;
        RULE 1 : IF service IS poor THEN tip IS cheap WITH 0.8;
    END_RULEBLOCK
    END_FUNCTION_BLOCK

Choices (documented in docs/interchange.md):
- Terms: point lists, singletons (a number), jFuzzyLogic's lower-case shapes (`trian`, `trape`,
  `gauss`, `gauss2`, `gbell`, `sigm`, `dsigm`, `cosine`) and fuzzylite's class names with
  fuzzylite's parameter order (`Gaussian 0 1.5`, `Linear 1 2 3`, `Function sin(x)`).
- A point list is a `discrete` term, except that exactly (a,0) (b,h) (c,0) with a < b < c is
  `triangle(a, b, c)` of height h and (a,0) (b,h) (c,h) (d,0) with a < b < c < d is
  `trapezoid(a, b, c, d)`. The writer writes such triangles and trapezoids as those points and
  every other shape in fuzzylite's dialect, so that reading back gives the same term.
- `ACCU` may stand in DEFUZZIFY (fuzzylite, per output) or RULEBLOCK (the standard: every output
  the block concludes on); the writer puts it in DEFUZZIFY.
- Rules take fuzzylite's hedges (`IS very x`, `IS NOT x`) and parentheses; AND binds tighter
  than OR. Rule labels that are not numbers are kept as rule names.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

from fuzzc import ir
from fuzzc.errors import FuzzcError, suggest
from fuzzc.interop.common import (
    fmt_number,
    is_takagi_sugeno,
    name_from_file,
    parse_number,
    refuse,
    unique_names,
)
from fuzzc.language.formula import parse_formula, shadowed_names
from fuzzc.terms import FLL_NAMES, TERM_KINDS

FCL = "FCL"

TNORMS = {
    "MIN": "minimum",
    "PROD": "algebraic_product",
    "BDIF": "bounded_difference",
    "DPROD": "drastic_product",
    "EPROD": "einstein_product",
    "HPROD": "hamacher_product",
    "NMIN": "nilpotent_minimum",
    # jFuzzyLogic's names
    "DMIN": "drastic_product",
    "NIPMIN": "nilpotent_minimum",
    "HAMACHER": "hamacher_product",
}
SNORMS = {
    "MAX": "maximum",
    "ASUM": "algebraic_sum",
    "BSUM": "bounded_sum",
    "NSUM": "normalized_sum",
    "DSUM": "drastic_sum",
    "ESUM": "einstein_sum",
    "HSUM": "hamacher_sum",
    "NMAX": "nilpotent_maximum",
    "SUM": "unbounded_sum",
    # jFuzzyLogic's names
    "PROBOR": "algebraic_sum",
    "DMAX": "drastic_sum",
    "NIPMAX": "nilpotent_maximum",
    "EINSTEIN": "einstein_sum",
}
DEFUZZIFIERS = {
    "COG": "centroid",
    "COA": "bisector",
    "LM": "smallest_of_maximum",
    "RM": "largest_of_maximum",
    "MM": "mean_of_maximum",
    "COGS": "weighted_average",
    "COGF": "weighted_average",  # jFuzzyLogic: centre of gravity of functions (Sugeno)
    "COGSS": "weighted_sum",  # fuzzylite
}
TNORM_TO_FCL = {v: k for k, v in TNORMS.items() if k not in ("DMIN", "NIPMIN", "HAMACHER")}
SNORM_TO_FCL = {
    v: k for k, v in SNORMS.items() if k not in ("PROBOR", "DMAX", "NIPMAX", "EINSTEIN")
}
DEFUZZIFIER_TO_FCL = {v: k for k, v in DEFUZZIFIERS.items() if k != "COGF"}

# jFuzzyLogic sets OR with AND (and AND with OR) "to fulfill DeMorgan's law" (RuleBlock.fclTree):
# a block that names one of them gets the other's dual. Its own names pair as it pairs them
# (HAMACHER with EINSTEIN); an s-norm without a dual t-norm leaves AND at the default, MIN.
DUAL_OF_AND = {
    "MIN": "maximum",
    "PROD": "algebraic_sum",
    "BDIF": "bounded_sum",
    "DPROD": "drastic_sum",
    "EPROD": "einstein_sum",
    "HPROD": "hamacher_sum",
    "NMIN": "nilpotent_maximum",
    "DMIN": "drastic_sum",
    "NIPMIN": "nilpotent_maximum",
    "HAMACHER": "einstein_sum",
}
DUAL_OF_OR = {
    "MAX": "minimum",
    "ASUM": "algebraic_product",
    "BSUM": "bounded_difference",
    "DSUM": "drastic_product",
    "ESUM": "einstein_product",
    "HSUM": "hamacher_product",
    "NMAX": "nilpotent_minimum",
    "PROBOR": "algebraic_product",
    "DMAX": "drastic_product",
    "NIPMAX": "nilpotent_minimum",
    "EINSTEIN": "hamacher_product",
}

# jFuzzyLogic's shapes: (fuzzc kind, index of each fuzzc parameter in the FCL list)
JFUZZYLOGIC_TERMS: dict[str, tuple[str, tuple[int, ...]]] = {
    "trian": ("triangle", (0, 1, 2)),
    "trape": ("trapezoid", (0, 1, 2, 3)),
    "gauss": ("gaussian", (0, 1)),  # mean, standard deviation
    "gauss2": ("gaussian_product", (0, 1, 2, 3)),
    "gbell": ("bell", (2, 0, 1)),  # a (width), b (slope), mean
    "sigm": ("sigmoid", (1, 0)),  # gain, centre
    "dsigm": ("sigmoid_difference", (1, 0, 2, 3)),  # gain1, centre1, gain2, centre2
    # net_max (half the width), offset (centre): jFuzzyLogic's cosine spans offset -+ net_max
    "cosine": ("cosine", (1, 0)),
}
# jFuzzyLogic parameters that fuzzc's kind scales: (kind, fuzzc parameter index) -> factor
JFUZZYLOGIC_SCALES = {("cosine", 1): 2.0}
HEDGES = frozenset(h for h in ir.HEDGES if h not in ("not", "any"))

_TOKEN = re.compile(
    r"""
    (?P<comment>\(\*.*?\*\)|/\*.*?\*/|//[^\n]*|\#[^\n]*)
  | (?P<space>\s+)
  | (?P<number>[+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?(?![A-Za-z_]))
  | (?P<word>[A-Za-z_][A-Za-z0-9_.]*(?<!\.))
  | (?P<symbol>:=|\.\.|[:;(),|+\-*/^%<>=!&~])
    """,
    re.VERBOSE | re.DOTALL,
)
BLOCK_KEYWORDS = {"VAR_INPUT", "VAR_OUTPUT", "FUZZIFY", "DEFUZZIFY", "RULEBLOCK"}


@dataclass(frozen=True)
class _Token:
    kind: str
    text: str
    span: ir.Span
    start: int  # offset in the text, for formulas taken verbatim
    end: int

    @property
    def upper(self) -> str:
        return self.text.upper()


# ------------------------------------------------------------------------------------ reader


class _Parser:
    def __init__(self, text: str, file: str) -> None:
        self.text = text
        self.file = file
        self.tokens = self.tokenize()
        self.i = 0
        # What FUZZIFY/DEFUZZIFY blocks said about each declared variable, by name, in
        # declaration order: span, terms, term_spans, and range/method/accu/... when given.
        self.inputs: dict[str, dict] = {}
        self.outputs: dict[str, dict] = {}

    # -- tokens -------------------------------------------------------------------------------
    def tokenize(self) -> list[_Token]:
        tokens = []
        line, line_start, pos = 1, 0, 0
        while pos < len(self.text):
            match = _TOKEN.match(self.text, pos)
            column = pos - line_start + 1
            if not match:
                span = ir.Span(self.file, line, column, line, column + 1)
                raise self.error(f"unexpected character {self.text[pos]!r}", span)
            kind = match.lastgroup or ""
            value = match.group()
            if kind not in ("comment", "space"):
                span = ir.Span(self.file, line, column, line, column + len(value))
                tokens.append(_Token(kind, value, span, pos, match.end()))
            newlines = value.count("\n")
            if newlines:
                line += newlines
                line_start = pos + value.rfind("\n") + 1
            pos = match.end()
        end = ir.Span(self.file, line, pos - line_start + 1)
        tokens.append(_Token("end", "", end, pos, pos))
        return tokens

    def error(self, message: str, span: ir.Span, hint: str | None = None) -> FuzzcError:
        return FuzzcError(message, span, hint, source=self.text)

    @property
    def token(self) -> _Token:
        return self.tokens[self.i]

    def next(self) -> _Token:
        token = self.tokens[self.i]
        if token.kind != "end":
            self.i += 1
        return token

    def at(self, *words: str) -> bool:
        return self.token.kind == "word" and self.token.upper in words

    def at_symbol(self, symbol: str) -> bool:
        return self.token.kind == "symbol" and self.token.text == symbol

    def expect_word(self, *words: str) -> _Token:
        if not self.at(*words):
            raise self.error(
                f"expected {' or '.join(words)}, found {self.describe()}", self.token.span
            )
        return self.next()

    def expect_symbol(self, symbol: str) -> _Token:
        if not self.at_symbol(symbol):
            raise self.error(f"expected '{symbol}', found {self.describe()}", self.token.span)
        return self.next()

    def optional_semicolon(self) -> None:
        if self.at_symbol(";"):
            self.next()

    def name(self, what: str) -> _Token:
        if self.token.kind != "word":
            raise self.error(f"expected {what}, found {self.describe()}", self.token.span)
        return self.next()

    def number(self) -> float:
        token = self.token
        if token.kind == "number" or (token.kind == "word" and token.upper in ("NAN", "INF")):
            self.next()
            return parse_number(token.text)
        if token.kind == "symbol" and token.text == "-" and self.tokens[self.i + 1].upper == "INF":
            self.next()
            self.next()
            return -math.inf
        raise self.error(f"expected a number, found {self.describe()}", token.span)

    def describe(self) -> str:
        return "the end of the file" if self.token.kind == "end" else repr(self.token.text)

    # -- structure ----------------------------------------------------------------------------
    def read(self, block: str | None = None) -> ir.FuzzySystem:
        """The file's one FUNCTION_BLOCK, or the one named `block` of several."""
        found: list[tuple[str, ir.Span, ir.FuzzySystem]] = []
        while True:
            found.append(self.function_block())
            if self.token.kind == "end":
                break
            if not self.at("FUNCTION_BLOCK"):
                raise self.error(
                    f"unexpected {self.describe()} after END_FUNCTION_BLOCK",
                    self.token.span,
                    "an FCL file ends with END_FUNCTION_BLOCK, or holds further FUNCTION_BLOCKs",
                )
        names = [name for name, _, _ in found]
        if block is None:
            if len(found) == 1:
                return found[0][2]
            listed = ", ".join(repr(n) if n else "(unnamed)" for n in names)
            raise self.error(
                f"this file holds {len(found)} function blocks ({listed}); choose one",
                found[1][1],
                "name it with --block NAME (the API's block= argument)",
            )
        matches = [entry for entry in found if entry[0] == block]
        if not matches:
            raise self.error(
                f"no function block named {block!r} in this file",
                found[0][1],
                suggest(block, names) or "its blocks: " + ", ".join(repr(n) for n in names),
            )
        if len(matches) > 1:
            raise self.error(f"two function blocks are named {block!r}", matches[1][1])
        return matches[0][2]

    def function_block(self) -> tuple[str, ir.Span, ir.FuzzySystem]:
        start = self.expect_word("FUNCTION_BLOCK")
        self.inputs, self.outputs = {}, {}
        name = ""
        if self.token.kind == "word" and self.token.upper not in BLOCK_KEYWORDS:
            name = self.next().text
        blocks: list[ir.RuleBlock] = []
        while not self.at("END_FUNCTION_BLOCK"):
            if self.at("VAR_INPUT", "VAR_OUTPUT"):
                self.declarations()
            elif self.at("FUZZIFY"):
                self.fuzzify()
            elif self.at("DEFUZZIFY"):
                self.defuzzify()
            elif self.at("RULEBLOCK"):
                blocks.append(self.rule_block())
            else:
                raise self.error(
                    f"expected VAR_INPUT, VAR_OUTPUT, FUZZIFY, DEFUZZIFY, RULEBLOCK or "
                    f"END_FUNCTION_BLOCK, found {self.describe()}",
                    self.token.span,
                )
        self.next()
        return name, start.span, self.build(name or name_from_file(self.file), blocks, start.span)

    def declarations(self) -> None:
        section = self.next()
        table = self.inputs if section.upper == "VAR_INPUT" else self.outputs
        while not self.at("END_VAR"):
            name = self.name("a variable name")
            self.expect_symbol(":")
            self.name("a type such as REAL")
            if self.at_symbol(":="):  # an initial value: no meaning for a fuzzy system
                self.next()
                self.number()
            self.optional_semicolon()
            if name.text in self.inputs or name.text in self.outputs:
                raise self.error(f"variable {name.text!r} is declared twice", name.span)
            entry: dict = {"span": name.span, "terms": [], "term_spans": {}}
            table[name.text] = entry
            if self.at("RANGE"):  # jFuzzyLogic: `inVar : REAL; RANGE := (0 .. 10);`
                self.universe_range(entry)
                self.optional_semicolon()
        self.next()

    def variable(self, table: dict[str, dict], kind: str) -> tuple[str, dict]:
        name = self.name(f"the name of an {kind} variable")
        if name.text not in table:
            raise self.error(
                f"{name.text!r} is not declared in VAR_{kind.upper()}",
                name.span,
                suggest(name.text, table),
            )
        return name.text, table[name.text]

    def fuzzify(self) -> None:
        self.next()
        _, entry = self.variable(self.inputs, "input")
        while not self.at("END_FUZZIFY"):
            if not self.common_property(entry):
                raise self.error(
                    f"expected TERM, RANGE, LOCK or ENABLED, found {self.describe()}",
                    self.token.span,
                )
        self.next()

    def defuzzify(self) -> None:
        self.next()
        _, entry = self.variable(self.outputs, "output")
        while not self.at("END_DEFUZZIFY"):
            if self.common_property(entry):
                continue
            keyword = self.expect_word("METHOD", "ACCU", "DEFAULT")
            if keyword.upper == "METHOD":
                self.expect_symbol(":")
                entry["method"] = self.method(DEFUZZIFIERS, "defuzzification method")
            elif keyword.upper == "ACCU":
                self.expect_symbol(":")
                entry["accu"] = self.method(SNORMS, "accumulation method")
            else:
                self.expect_symbol(":=")
                if self.at("NC"):  # the standard's "no change": keep the previous value
                    self.next()
                    entry["lock_previous"] = True
                    self.optional_semicolon()
                    continue
                entry["default"] = self.number()
                if self.at_symbol("|"):
                    self.next()
                    self.expect_word("NC")
                    entry["lock_previous"] = True
            self.optional_semicolon()
        self.next()

    def common_property(self, entry: dict) -> bool:
        """TERM, RANGE, LOCK and ENABLED, which FUZZIFY and DEFUZZIFY share."""
        if self.at("TERM"):
            self.next()
            term = self.term()
            if term.name in entry["term_spans"]:
                # fuzzylite writes MATLAB's repeated names as they are, and its rules then mean
                # the last term of that name: the earlier one gets a suffix, this one the name
                terms = entry["terms"]
                index = next(i for i, t in enumerate(terms) if t.name == term.name)
                renamed = unique_names([*(t.name for t in terms), term.name])[index]
                terms[index] = replace(terms[index], name=renamed)
                entry["term_spans"][renamed] = terms[index].span
            entry["term_spans"][term.name] = term.span
            entry["terms"].append(term)
        elif self.at("RANGE"):
            self.universe_range(entry)
        elif self.at("LOCK"):
            self.next()
            self.expect_symbol(":")
            while True:
                flag = self.expect_word("PREVIOUS", "RANGE")
                entry["lock_" + flag.upper.lower()] = True
                if not self.at_symbol("|"):
                    break
                self.next()
        elif self.at("ENABLED"):
            self.next()
            self.expect_symbol(":")
            entry["enabled"] = self.expect_word("TRUE", "FALSE").upper == "TRUE"
        else:
            return False
        self.optional_semicolon()
        return True

    def universe_range(self, entry: dict) -> None:
        keyword = self.next()
        self.expect_symbol(":=")
        self.expect_symbol("(")
        lo = self.number()
        self.expect_symbol("..")
        hi = self.number()
        self.expect_symbol(")")
        if "range" in entry and entry["range"] != (lo, hi):
            first = entry["range_span"]
            raise self.error(
                f"a second RANGE ({fmt_number(lo)} .. {fmt_number(hi)}) for this variable",
                keyword.span,
                f"the first, at {first.line}:{first.column}, says "
                f"({fmt_number(entry['range'][0])} .. {fmt_number(entry['range'][1])})",
            )
        entry["range"] = (lo, hi)
        entry["range_span"] = keyword.span

    def method(self, names: dict[str, str], what: str) -> str | None:
        token = self.name(f"a {what}")
        if token.upper == "NONE":
            return None
        if token.upper not in names:
            raise self.error(
                f"unknown {what} {token.text!r}",
                token.span,
                suggest(token.upper, names) or f"expected one of {', '.join(names)}",
            )
        return names[token.upper]

    # -- terms --------------------------------------------------------------------------------
    def term(self) -> ir.Term:
        name = self.name("a term name")
        self.expect_symbol(":=")
        span = name.span
        if self.at_symbol("("):
            term = self.points(name.text, span)
        elif self.token.kind == "number" or self.at_symbol("-") or self.at("NAN", "INF"):
            term = ir.Term(name.text, "constant", (self.number(),), span=span)
        elif self.token.kind == "word" and self.token.text == "Function":
            self.next()
            start = self.token.start
            while not (self.at_symbol(";") or self.at("TERM", "END_FUZZIFY", "END_DEFUZZIFY")):
                if self.token.kind == "end":
                    raise self.error("the formula has no ';' at its end", span)
                self.next()
            formula = self.text[start : self.token.start].strip()
            term = ir.Term(name.text, "function", formula=formula, span=span)
        else:
            term = self.shape(name.text, span)
        self.optional_semicolon()
        return term

    def shape(self, name: str, span: ir.Span) -> ir.Term:
        kind_token = self.name("a term type")
        params: list[float] = []
        while not self.at_symbol(";") and not self.at("TERM", "END_FUZZIFY", "END_DEFUZZIFY"):
            if self.at_symbol(",") or self.at_symbol("(") or self.at_symbol(")"):
                self.next()  # jFuzzyLogic allows "trian 0, 5, 10"
                continue
            params.append(self.number())
        word = kind_token.text
        if word.lower() in JFUZZYLOGIC_TERMS and word not in FLL_NAMES:
            # jFuzzyLogic's names in any case; `Cosine` (capitalised) is fuzzylite's, whose
            # parameters come in the other order
            word = word.lower()
            kind, order = JFUZZYLOGIC_TERMS[word]
            if len(params) != len(order):
                raise self.error(
                    f"{word} takes {len(order)} parameters, found {len(params)}", kind_token.span
                )
            values = tuple(
                params[i] * JFUZZYLOGIC_SCALES.get((kind, k), 1.0) for k, i in enumerate(order)
            )
            return ir.Term(name, kind, values, span=span)
        if word == "singletons":
            raise self.error(
                "jFuzzyLogic's 'singletons' terms are not supported",
                kind_token.span,
                "write one singleton term per value",
            )
        if word not in FLL_NAMES:
            known = [*JFUZZYLOGIC_TERMS, *FLL_NAMES]
            raise self.error(
                f"unknown term type {word!r}",
                kind_token.span,
                suggest(word, known) or f"expected one of {', '.join(known)}",
            )
        kind = FLL_NAMES[word]
        spec = TERM_KINDS[kind]
        height = 1.0
        if not spec.variadic and spec.has_height and len(params) == len(spec.params) + 1:
            height = params.pop()
        if not spec.variadic and len(params) != len(spec.params):
            raise self.error(
                f"{word} takes {len(spec.params)} parameters, found {len(params)}", kind_token.span
            )
        if kind == "discrete" and len(params) % 2:
            height = params.pop()  # x y pairs, then the height
        return ir.Term(name, kind, tuple(params), height, span=span)

    def points(self, name: str, span: ir.Span) -> ir.Term:
        xs: list[float] = []
        ys: list[float] = []
        while self.at_symbol("("):
            self.next()
            xs.append(self.number())
            self.expect_symbol(",")
            ys.append(self.number())
            self.expect_symbol(")")
        return points_term(name, xs, ys, span)

    # -- rules --------------------------------------------------------------------------------
    def rule_block(self) -> ir.RuleBlock:
        start = self.next()
        name = ""
        if self.token.kind == "word" and self.token.upper not in (
            "AND", "OR", "ACT", "ACCU", "RULE", "ENABLED", "END_RULEBLOCK"
        ):  # fmt: skip
            name = self.next().text
        settings: dict = {}
        rules: list[ir.Rule] = []
        while not self.at("END_RULEBLOCK"):
            keyword = self.expect_word("AND", "OR", "ACT", "ACCU", "RULE", "ENABLED")
            if keyword.upper == "RULE":
                rules.append(self.rule(keyword.span))
                continue
            self.expect_symbol(":")
            if keyword.upper == "AND":
                word = self.token.upper
                settings["conjunction"] = self.method(TNORMS, "AND method (t-norm)")
                settings["paired_disjunction"] = DUAL_OF_AND.get(word, "maximum")
            elif keyword.upper == "OR":
                word = self.token.upper
                settings["disjunction"] = self.method(SNORMS, "OR method (s-norm)")
                settings["paired_conjunction"] = DUAL_OF_OR.get(word, "minimum")
            elif keyword.upper == "ACT":
                settings["implication"] = self.method(TNORMS, "ACT method (t-norm)")
            elif keyword.upper == "ACCU":
                accu = self.method(SNORMS, "ACCU method (s-norm)")
                settings.setdefault("accu", (accu, keyword.span))
            else:
                settings["enabled"] = self.expect_word("TRUE", "FALSE").upper == "TRUE"
            self.optional_semicolon()
        self.next()
        if "accu" in settings:  # the standard's place: it applies to this block's outputs
            accu, _ = settings.pop("accu")
            for rule in rules:
                for consequent in rule.consequents:
                    entry = self.outputs.get(consequent.variable)
                    if entry is not None:
                        entry.setdefault("accu", accu)
        # Neither AND nor OR: jFuzzyLogic's MIN and MAX. `AND : NONE;` pairs with no OR.
        conjunction = settings.get("conjunction", settings.get("paired_conjunction", "minimum"))
        disjunction = settings.get("disjunction", settings.get("paired_disjunction", "maximum"))
        if "conjunction" in settings and settings["conjunction"] is None:
            disjunction = settings.get("disjunction")
        if "disjunction" in settings and settings["disjunction"] is None:
            conjunction = settings.get("conjunction")
        return ir.RuleBlock(
            name=name,
            rules=tuple(rules),
            conjunction=conjunction,
            disjunction=disjunction,
            implication=settings.get("implication"),
            enabled=settings.get("enabled", True),
            span=start.span,
        )

    def rule(self, span: ir.Span) -> ir.Rule:
        label = self.next()
        rule_name = None if label.kind == "number" else label.text
        self.expect_symbol(":")
        self.expect_word("IF")
        antecedent = self.disjunction()
        self.expect_word("THEN")
        consequents = [self.proposition()]
        # fuzzylite joins conclusions with AND, jFuzzyLogic (and the standard) with commas
        while self.at("AND") or self.at_symbol(","):
            self.next()
            consequents.append(self.proposition())
        weight = 1.0
        if self.at("WITH"):
            self.next()
            weight = self.number()
        self.optional_semicolon()
        return ir.Rule(antecedent, tuple(consequents), weight, name=rule_name, span=span)

    def disjunction(self) -> ir.Expression:
        left = self.conjunction()
        while self.at("OR"):
            token = self.next()
            left = ir.Or(left, self.conjunction(), span=token.span)
        return left

    def conjunction(self) -> ir.Expression:
        left = self.negation()
        while self.at("AND"):
            token = self.next()
            left = ir.And(left, self.negation(), span=token.span)
        return left

    def negation(self) -> ir.Expression:
        if self.at("NOT"):
            token = self.next()
            return ir.Not(self.negation(), span=token.span)
        if self.at_symbol("("):
            self.next()
            inner = self.disjunction()
            self.expect_symbol(")")
            return inner
        return self.proposition()

    def proposition(self) -> ir.Proposition:
        variable = self.name("a variable name")
        self.expect_word("IS")
        hedges: list[str] = []
        while self.token.kind == "word" and self.token.text.lower() in (*HEDGES, "not", "any"):
            word = self.token.text.lower()
            following = self.tokens[self.i + 1]
            # a hedge is followed by another word; `x IS any` alone is the hedge any
            if word != "any" and not (following.kind == "word" and following.upper not in (
                "AND", "OR", "THEN", "WITH"
            )):  # fmt: skip
                break
            hedges.append(word)
            self.next()
            if word == "any":
                return ir.Proposition(variable.text, None, tuple(hedges), span=variable.span)
        term = self.name("a term name")
        return ir.Proposition(variable.text, term.text, tuple(hedges), span=variable.span)

    # -- the system ---------------------------------------------------------------------------
    def build(self, name: str, blocks: list[ir.RuleBlock], span: ir.Span) -> ir.FuzzySystem:
        inputs = []
        for var_name, e in self.inputs.items():
            lo, hi = self.universe(var_name, e)
            inputs.append(
                ir.InputVariable(
                    var_name,
                    lo,
                    hi,
                    tuple(e["terms"]),
                    enabled=e.get("enabled", True),
                    lock_range=e.get("lock_range", False),
                    span=e["span"],
                )
            )
        outputs = []
        for var_name, e in self.outputs.items():
            lo, hi = self.universe(var_name, e)
            method = e.get("method", "centroid")
            if method in ir.WEIGHTED_DEFUZZIFIERS:
                defuzzifier = ir.Defuzzifier(method, ts_type="automatic")
                aggregation = e.get("accu")
            else:
                defuzzifier = ir.Defuzzifier(method)
                aggregation = e.get("accu", "maximum")
            outputs.append(
                ir.OutputVariable(
                    var_name,
                    lo,
                    hi,
                    tuple(e["terms"]),
                    enabled=e.get("enabled", True),
                    aggregation=aggregation,
                    defuzzifier=defuzzifier,
                    default=e.get("default", ir.NAN),
                    lock_previous=e.get("lock_previous", False),
                    lock_range=e.get("lock_range", False),
                    span=e["span"],
                )
            )
        return ir.FuzzySystem(name, tuple(inputs), tuple(outputs), tuple(blocks), span=span)

    def universe(self, name: str, entry: dict) -> tuple[float, float]:
        if "range" in entry:
            return entry["range"]
        # The standard leaves RANGE optional: jFuzzyLogic takes the union of what each term
        # covers (Variable.estimateUniverse), and so does this reader.
        if not entry["terms"]:
            raise self.error(
                f"variable {name!r} has no RANGE and no terms to infer it from",
                entry["span"],
                "add RANGE := (min .. max);",
            )
        extents = []
        for term in entry["terms"]:
            extent = term_extent(term)
            if extent is None:
                raise self.error(
                    f"variable {name!r} has no RANGE, and its {term.kind} term {term.name!r} "
                    "has no extent to infer one from",
                    term.span or entry["span"],
                    f"add RANGE := (min .. max); to {name!r}",
                )
            extents.append(extent)
        return min(lo for lo, _ in extents), max(hi for _, hi in extents)


def term_extent(term: ir.Term) -> tuple[float, float] | None:
    """Where a term lives, as jFuzzyLogic's `estimateUniverse` of each shape says; None for
    shapes with no such extent (functions, linear terms, ramps to infinity)."""
    p = term.params
    kind = term.kind
    if kind == "discrete":
        xs = p[0::2]
        return (min(xs), max(xs)) if xs else None
    if kind in ("triangle", "trapezoid", "constant", "rectangle", "pi_shape", "s_shape",
                "z_shape", "ramp"):  # fmt: skip
        values = p
    elif kind == "gaussian":  # mean -+ 4 sigma
        values = (p[0] - 4 * p[1], p[0] + 4 * p[1])
    elif kind == "gaussian_product":
        values = (p[0] - 4 * p[1], p[2] + 4 * p[3])
    elif kind == "bell":  # where the bell falls to 0.001
        delta = 999 ** (1 / (2 * p[2])) * p[1] if p[2] else math.inf
        values = (p[0] - delta, p[0] + delta)
    elif kind == "sigmoid":  # inflection -+ 9 / |slope|
        reach = 9 / abs(p[1]) if p[1] else math.inf
        values = (p[0] - reach, p[0] + reach)
    elif kind in ("sigmoid_difference", "sigmoid_product"):
        left = 9 / abs(p[1]) if p[1] else math.inf
        right = 9 / abs(p[2]) if p[2] else math.inf
        values = (p[0] - left, p[0] + left, p[3] - right, p[3] + right)
    elif kind == "cosine":
        values = (p[0] - p[1] / 2, p[0] + p[1] / 2)
    else:
        return None
    if not values or not all(math.isfinite(v) for v in values):
        return None
    return min(values), max(values)


def points_term(name: str, xs: list[float], ys: list[float], span: ir.Span | None) -> ir.Term:
    """A point list as a term: a triangle or trapezoid when it is exactly one, else discrete."""
    increasing = all(a < b for a, b in zip(xs, xs[1:], strict=False))
    if increasing and len(xs) == 3 and ys[0] == ys[2] == 0.0 and 0.0 < ys[1] <= 1.0:
        return ir.Term(name, "triangle", tuple(xs), ys[1], span=span)
    if (
        increasing
        and len(xs) == 4
        and ys[0] == ys[3] == 0.0
        and ys[1] == ys[2]
        and 0.0 < ys[1] <= 1.0
    ):
        return ir.Term(name, "trapezoid", tuple(xs), ys[1], span=span)
    params = tuple(v for pair in zip(xs, ys, strict=True) for v in pair)
    return ir.Term(name, "discrete", params, span=span)


def read(text: str, file: str = "<string>", block: str | None = None) -> ir.FuzzySystem:
    """A .fcl file as IR: its one FUNCTION_BLOCK, or the one named `block` when it has several
    (jFuzzyLogic allows that); anything after the last END_FUNCTION_BLOCK is an error."""
    return _Parser(text, file).read(block)


# ------------------------------------------------------------------------------------ writer

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*$")
_RESERVED = {
    "IF", "THEN", "AND", "OR", "NOT", "IS", "WITH", "TERM", "RANGE", "METHOD", "ACCU", "ACT",
    "DEFAULT", "RULE", "LOCK", "ENABLED", "NC", "END_VAR", "END_FUZZIFY", "END_DEFUZZIFY",
    "END_RULEBLOCK", "END_FUNCTION_BLOCK", "FUNCTION_BLOCK", "VAR_INPUT", "VAR_OUTPUT",
    "FUZZIFY", "DEFUZZIFY", "RULEBLOCK",
    *(h.upper() for h in ir.HEDGES),
}  # fmt: skip


def write(system: ir.FuzzySystem) -> str:
    """The system as a .fcl file; FuzzcError for what FCL cannot express (construct and line)."""
    return _Writer(system).write()


class _Writer:
    def __init__(self, system: ir.FuzzySystem) -> None:
        self.system = system

    def identifier(self, name: str, what: str, span: ir.Span | None) -> str:
        if not _IDENTIFIER.match(name) or name.upper() in _RESERVED:
            raise refuse(
                FCL,
                f"the {what} name {name!r}",
                span,
                "FCL names are plain identifiers (letters, digits, _) that are not keywords",
            )
        return name

    def write(self) -> str:
        s = self.system
        if s.safety:
            raise refuse(FCL, "safety constraints", s.safety[0].span)
        lines = [f"FUNCTION_BLOCK {self.identifier(s.name, 'system', s.span)}", ""]
        lines.append("VAR_INPUT")
        lines += [f"  {self.identifier(v.name, 'variable', v.span)} : REAL;" for v in s.inputs]
        lines += ["END_VAR", "", "VAR_OUTPUT"]
        lines += [f"  {self.identifier(v.name, 'variable', v.span)} : REAL;" for v in s.outputs]
        lines += ["END_VAR", ""]
        for variable in s.inputs:
            lines += [f"FUZZIFY {variable.name}", *self.common(variable), "END_FUZZIFY", ""]
        for variable in s.outputs:
            lines += [f"DEFUZZIFY {variable.name}", *self.common(variable)]
            lines += [*self.defuzzify(variable), "END_DEFUZZIFY", ""]
        for block in s.rule_blocks:
            lines += [*self.rule_block(block), ""]
        lines.append("END_FUNCTION_BLOCK")
        return "\n".join(lines) + "\n"

    def common(self, variable: ir.Variable) -> list[str]:
        lines = [f"  RANGE := ({fmt_number(variable.minimum)} .. {fmt_number(variable.maximum)});"]
        lines += [
            f"  TERM {self.identifier(t.name, 'term', t.span)} := {self.term(t)};"
            for t in variable.terms
        ]
        locks = []
        if isinstance(variable, ir.OutputVariable) and variable.lock_previous:
            locks.append("PREVIOUS")
        if variable.lock_range:
            locks.append("RANGE")
        if locks:
            lines.append(f"  LOCK : {' | '.join(locks)};")
        if not variable.enabled:
            lines.append("  ENABLED : FALSE;")
        return lines

    def term(self, term: ir.Term) -> str:
        p = term.params
        if term.kind == "constant":
            return fmt_number(p[0])
        if term.kind == "function":
            if not term.formula or ";" in term.formula:
                raise refuse(FCL, f"the formula of term {term.name!r}", term.span)
            try:
                shadowed = shadowed_names(parse_formula(term.formula))
            except FuzzcError:
                shadowed = []  # the checker reports formulas that do not parse
            if shadowed:
                raise refuse(
                    FCL,
                    f"the formula of {term.name!r}, which reads the variable {shadowed[0]!r}",
                    term.span,
                    f"fuzzylite reads that name as its function {shadowed[0]}()",
                )
            return f"Function {term.formula}"
        if term.kind == "discrete":
            pairs = [
                f"({fmt_number(x)}, {fmt_number(y)})" for x, y in zip(p[0::2], p[1::2], strict=True)
            ]
            shaped = points_term(term.name, list(p[0::2]), list(p[1::2]), None).kind != "discrete"
            if shaped or term.height != 1.0:
                # Points that would read back as a triangle or trapezoid (same numbers, another
                # kind), or a height a point list has no place for: fuzzylite's class name.
                values = [*p, term.height] if term.height != 1.0 else list(p)
                return f"Discrete {' '.join(fmt_number(v) for v in values)}"
            return " ".join(pairs)
        h = term.height
        if term.kind == "triangle" and p[0] < p[1] < p[2] and 0.0 < h <= 1.0:
            return (
                f"({fmt_number(p[0])}, 0) ({fmt_number(p[1])}, {fmt_number(h)}) "
                f"({fmt_number(p[2])}, 0)"
            )
        if term.kind == "trapezoid" and p[0] < p[1] < p[2] < p[3] and 0.0 < h <= 1.0:
            return " ".join(
                f"({fmt_number(x)}, {fmt_number(y)})"
                for x, y in zip(p, (0.0, h, h, 0.0), strict=True)
            )
        values = [fmt_number(v) for v in p]
        if term.height != 1.0:
            values.append(fmt_number(term.height))
        return " ".join([TERM_KINDS[term.kind].fll, *values])

    def defuzzify(self, variable: ir.OutputVariable) -> list[str]:
        d = variable.defuzzifier
        if d is None:
            raise refuse(FCL, f"output {variable.name!r} without a defuzzifier", variable.span)
        if d.kind in ir.INTEGRAL_DEFUZZIFIERS and (d.resolution, d.sampling) != (1000, "midpoint"):
            raise refuse(
                FCL,
                f"resolution {d.resolution} ({d.sampling}) of output {variable.name!r}",
                variable.span,
                "FCL states no resolution; readers integrate at 1000 midpoints",
            )
        lines = [f"  METHOD : {DEFUZZIFIER_TO_FCL[d.kind]};"]
        if variable.aggregation is not None:
            if variable.aggregation not in SNORM_TO_FCL:
                raise refuse(FCL, f"aggregation {variable.aggregation!r}", variable.span)
            lines.append(f"  ACCU : {SNORM_TO_FCL[variable.aggregation]};")
        elif d.kind in ir.INTEGRAL_DEFUZZIFIERS:
            lines.append("  ACCU : NONE;")
        if d.kind in ir.WEIGHTED_DEFUZZIFIERS and d.ts_type not in (None, "automatic"):
            # FCL has no Takagi-Sugeno/Tsukamoto flag: fuzzylite infers it from the terms
            inferred = "takagi_sugeno" if is_takagi_sugeno(variable) else None
            if d.ts_type != inferred and not (d.ts_type == "tsukamoto" and inferred is None):
                raise refuse(
                    FCL, f"the weighted type {d.ts_type!r} of {variable.name!r}", variable.span
                )
        lines.append(f"  DEFAULT := {fmt_number(variable.default)};")
        return lines

    def rule_block(self, block: ir.RuleBlock) -> list[str]:
        if block.activation.kind != "general":
            raise refuse(FCL, f"activation {block.activation.kind!r}", block.span)
        if block.role or block.fusion:
            raise refuse(FCL, f"the role of rule block {block.name!r}", block.span)
        name = self.identifier(block.name, "rule block", block.span) if block.name else ""
        lines = [f"RULEBLOCK {name}".rstrip()]
        # AND and OR both, NONE included: a reader pairs a missing one with the other's dual
        # (jFuzzyLogic's De Morgan rule), and gives MIN and MAX when both are missing.
        for keyword, attribute, names in (
            ("AND", "conjunction", TNORM_TO_FCL),
            ("OR", "disjunction", SNORM_TO_FCL),
        ):
            value = getattr(block, attribute)
            lines.append(f"  {keyword} : {'NONE' if value is None else names[value]};")
        if block.implication is not None:
            lines.append(f"  ACT : {TNORM_TO_FCL[block.implication]};")
        if not block.enabled:
            lines.append("  ENABLED : FALSE;")
        for k, rule in enumerate(block.rules, start=1):
            lines.append(f"  {self.rule(rule, k)}")
        lines.append("END_RULEBLOCK")
        return lines

    def rule(self, rule: ir.Rule, index: int) -> str:
        if not rule.enabled:
            raise refuse(FCL, "a disabled rule", rule.span)
        label = self.identifier(rule.name, "rule", rule.span) if rule.name else str(index)
        # Rule text in lower case, as fuzzylite writes it: its FclImporter hands the text to its
        # case-sensitive rule parser (and drops rules it cannot parse); other readers take any case.
        then = " and ".join(self.proposition(c) for c in rule.consequents)
        text = f"RULE {label} : if {self.expression(rule.antecedent, 0)} then {then}"
        if rule.weight != 1.0:
            text += f" with {fmt_number(rule.weight)}"
        return text + ";"

    def expression(self, node: ir.Expression, context: int) -> str:
        """Infix text with parentheses only where precedence (NOT > AND > OR) needs them."""
        if isinstance(node, ir.Proposition):
            return self.proposition(node)
        if isinstance(node, ir.Not):
            return f"not ({self.expression(node.operand, 0)})"
        level = 2 if isinstance(node, ir.And) else 1
        word = "and" if level == 2 else "or"
        # the right operand of a left-associative chain needs parentheses at the same level
        text = (
            f"{self.expression(node.left, level)} {word} {self.expression(node.right, level + 1)}"
        )
        return f"({text})" if context > level else text

    def proposition(self, p: ir.Proposition) -> str:
        words = list(p.hedges)
        if p.term is not None:
            words.append(p.term)
        return f"{p.variable} is {' '.join(words)}"
