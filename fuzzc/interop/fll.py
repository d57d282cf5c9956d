"""FuzzyLite Language (FLL) reader and writer, as pyfuzzylite 8.0.6 reads and writes it.

The reader follows `fuzzylite.importer.FllImporter` line by line: `#` comments, `key: value`
lines grouped under `Engine:`, `InputVariable:`, `OutputVariable:` and `RuleBlock:`, fuzzylite's
defaults for what a file leaves out (no lock-range, no aggregation, no operators, default NaN),
names made identifiers as `Op.as_identifier` does, and rules parsed with fuzzylite's precedence
(`and` binds tighter than `or`, both left-associative, parentheses group). Every error is a
FuzzcError at the file, line and column of the offending text.

The writer emits one FLL file that fuzzylite reads back into the same system, numbers in full
precision (`repr`), so `read(write(s)) == s` for every system FLL can express. What FLL cannot
express (NOT around a parenthesised antecedent, disabled rules, linspace sampling, ...)
is refused with a FuzzcError naming the construct and its line. Rule names, which fuzzylite does
not have, travel as a trailing `# name: NAME` comment that fuzzylite ignores and `read` restores.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

from fuzzc import ir
from fuzzc.errors import FuzzcError, suggest
from fuzzc.interop.common import name_from_file
from fuzzc.language.numbers import parse_number as strict_number
from fuzzc.terms import FLL_NAMES, TERM_KINDS

# --------------------------------------------------------------------------------- names

_NORM_NAMES = {
    "Minimum": "minimum",
    "AlgebraicProduct": "algebraic_product",
    "BoundedDifference": "bounded_difference",
    "DrasticProduct": "drastic_product",
    "EinsteinProduct": "einstein_product",
    "HamacherProduct": "hamacher_product",
    "NilpotentMinimum": "nilpotent_minimum",
    "Maximum": "maximum",
    "AlgebraicSum": "algebraic_sum",
    "BoundedSum": "bounded_sum",
    "DrasticSum": "drastic_sum",
    "EinsteinSum": "einstein_sum",
    "HamacherSum": "hamacher_sum",
    "NilpotentMaximum": "nilpotent_maximum",
    "NormalizedSum": "normalized_sum",
    "UnboundedSum": "unbounded_sum",
}
_NORM_FLL = {v: k for k, v in _NORM_NAMES.items()}
_DEFUZZIFIERS = {
    "Centroid": "centroid",
    "Bisector": "bisector",
    "SmallestOfMaximum": "smallest_of_maximum",
    "MeanOfMaximum": "mean_of_maximum",
    "LargestOfMaximum": "largest_of_maximum",
    "WeightedAverage": "weighted_average",
    "WeightedSum": "weighted_sum",
}
_DEFUZZIFIER_FLL = {v: k for k, v in _DEFUZZIFIERS.items()}
_TS_TYPES = {"Automatic": None, "TakagiSugeno": "takagi_sugeno", "Tsukamoto": "tsukamoto"}
_TS_FLL = {"takagi_sugeno": "TakagiSugeno", "tsukamoto": "Tsukamoto"}
_ACTIVATIONS = {
    "General": "general",
    "Proportional": "proportional",
    "Threshold": "threshold",
    "First": "first",
    "Last": "last",
    "Lowest": "lowest",
    "Highest": "highest",
}
_ACTIVATION_FLL = {v: k for k, v in _ACTIVATIONS.items()}
_COMPARATORS = ("<", "<=", "==", "!=", ">=", ">")
_HEDGES = frozenset(ir.HEDGES)
_SECTIONS = ("Engine", "InputVariable", "OutputVariable", "RuleBlock")
# A rule's name travels in a trailing comment, which fuzzylite ignores: `rule: ... # name: NAME`.
_RULE_NAME = re.compile(r"name:\s*([^\s#]+)")
# Operators fuzzylite's Function.format_infix spaces apart in antecedents (besides and/or).
_INFIX = re.compile(r"(\*\*|\.-|\.\+|[!~^*/%+\-(),])")


def _count(text: str) -> int:
    """A rule count: digits only (`int()` would also take `1_0` and ` 2`)."""
    if not re.fullmatch(r"[0-9]+", text):
        raise ValueError(text)
    return int(text)


def as_identifier(name: str) -> str:
    """fuzzylite's Op.as_identifier: keep letters, digits and '_'; never start with a digit."""
    name = "".join(c for c in name if c.isalnum() or c == "_") or "_"
    return f"_{name}" if name[0].isnumeric() else name


# --------------------------------------------------------------------------------- reader


@dataclass
class _Line:
    number: int
    text: str  # comment stripped, whitespace stripped
    column: int  # 1-based column of text[0] in the original line
    key: str = ""
    value: str = ""
    value_column: int = 1
    comment: str = ""  # what followed '#', for the `# name: NAME` of named rules


@dataclass
class _Section:
    kind: str
    lines: list[_Line] = field(default_factory=list)


class _Reader:
    def __init__(self, text: str, file: str) -> None:
        self.text = text
        self.file = file
        self._term_lines: dict[str, list[_Line]] = {}
        # identifier -> (the name as written, its line): two names must not become one
        self._variable_names: dict[str, tuple[str, _Line]] = {}

    def error(
        self,
        message: str,
        line: _Line,
        column: int | None = None,
        width: int = 1,
        hint: str | None = None,
    ) -> FuzzcError:
        col = column if column is not None else line.column
        span = ir.Span(self.file, line.number, col, line.number, col + max(width, 1))
        return FuzzcError(message, span, hint=hint, source=self.text)

    def span(self, line: _Line, column: int | None = None, width: int = 1) -> ir.Span:
        col = column if column is not None else line.column
        return ir.Span(self.file, line.number, col, line.number, col + width)

    # structure ------------------------------------------------------------------------------
    def lines(self) -> list[_Line]:
        result = []
        for number, raw in enumerate(self.text.split("\n"), start=1):
            cut = raw.find("#")
            body = raw if cut == -1 else raw[:cut]
            stripped = body.strip()
            if not stripped:
                continue
            line = _Line(number, stripped, len(body) - len(body.lstrip()) + 1)
            line.comment = raw[cut + 1 :].strip() if cut != -1 else ""
            key, sep, value = stripped.partition(":")
            if not sep:
                raise self.error(
                    f"expected 'key: value', found {stripped[:40]!r}",
                    line,
                    width=len(stripped),
                    hint="FLL lines read like `range: 0 10` or `term: low Triangle 0 1 2`",
                )
            line.key = key.strip()
            line.value = value.strip()
            offset = stripped.index(":") + 1
            line.value_column = line.column + offset + (len(value) - len(value.lstrip()))
            result.append(line)
        return result

    def read(self) -> ir.FuzzySystem:
        sections: list[_Section] = []
        for line in self.lines():
            if line.key in _SECTIONS:
                sections.append(_Section(line.key, [line]))
            elif not sections:
                raise self.error(
                    f"{line.key!r} outside any section",
                    line,
                    width=len(line.key),
                    hint="start with `Engine: NAME`",
                )
            else:
                sections[-1].lines.append(line)
        if not sections:
            raise FuzzcError(
                "empty FLL file: no Engine, InputVariable or OutputVariable",
                ir.Span(self.file, 1, 1),
                "an FLL file starts with `Engine: NAME`",
                source=self.text,
            )
        name, description = "", ""
        raw_inputs: list[_Section] = []
        raw_outputs: list[_Section] = []
        raw_blocks: list[_Section] = []
        for section in sections:
            if section.kind == "Engine":
                for line in section.lines:
                    if line.key == "Engine":
                        name = line.value
                    elif line.key == "description":
                        description = line.value
                    else:
                        raise self._unknown_key(line, "Engine")
            else:
                {
                    "InputVariable": raw_inputs,
                    "OutputVariable": raw_outputs,
                    "RuleBlock": raw_blocks,
                }[section.kind].append(section)
        inputs = [self.variable(s, output=False) for s in raw_inputs]
        outputs = [self.variable(s, output=True) for s in raw_outputs]
        # Linear terms need the number of inputs: fuzzylite's constant defaults to 0.
        n_inputs = len(inputs)
        inputs = [self._complete_linear(v, n_inputs) for v in inputs]
        outputs = [self._complete_linear(v, n_inputs) for v in outputs]
        variables = {v.name: v for v in (*inputs, *outputs)}
        blocks = [self.block(s, variables, {v.name for v in outputs}) for s in raw_blocks]
        first = sections[0].lines[0] if sections else None
        return ir.FuzzySystem(
            name=name or name_from_file(self.file),
            inputs=tuple(inputs),
            outputs=tuple(outputs),
            rule_blocks=tuple(blocks),
            description=description,
            span=self.span(first) if first else ir.Span(self.file, 1, 1),
        )

    def _unknown_key(self, line: _Line, section: str) -> FuzzcError:
        return self.error(f"{line.key!r} is not a property of {section}", line, width=len(line.key))

    def _complete_linear(self, variable: ir.Variable, n_inputs: int) -> ir.Variable:
        terms = []
        for term, line in zip(variable.terms, self._term_lines[variable.name], strict=True):
            if term.kind == "linear":
                if len(term.params) == n_inputs:
                    term = ir.Term(term.name, "linear", (*term.params, 0.0), span=term.span)
                elif len(term.params) != n_inputs + 1:
                    raise self.error(
                        f"linear term {term.name!r} has {len(term.params)} coefficients; "
                        f"expected {n_inputs} (one per input) or {n_inputs + 1} (with a constant)",
                        line,
                        line.value_column,
                        len(line.value),
                    )
            terms.append(term)
        return replace(variable, terms=tuple(terms))

    # variables --------------------------------------------------------------------------------
    def variable(self, section: _Section, output: bool) -> ir.Variable:
        kind = "OutputVariable" if output else "InputVariable"
        head = section.lines[0]
        props: dict = {
            "description": "",
            "enabled": True,
            "minimum": -math.inf,
            "maximum": math.inf,
            "lock_range": False,
        }
        if output:
            props.update(aggregation=None, defuzzifier=None, default=math.nan, lock_previous=False)
        terms: list[ir.Term] = []
        term_lines: list[_Line] = []
        name = head.value
        for line in section.lines[1:]:
            key, value = line.key, line.value
            if key == "description":
                props["description"] = value
            elif key == "enabled":
                props["enabled"] = self.boolean(line)
            elif key == "range":
                lo, hi = self.numbers(line, 2)
                props["minimum"], props["maximum"] = lo, hi
            elif key == "lock-range":
                props["lock_range"] = self.boolean(line)
            elif key == "term":
                terms.append(self.term(line))
                term_lines.append(line)
            elif output and key == "aggregation":
                props["aggregation"] = self.norm(line, ir.SNORMS)
            elif output and key == "defuzzifier":
                props["defuzzifier"] = self.defuzzifier(line)
            elif output and key == "default":
                props["default"] = self.number(line, line.value, line.value_column)
            elif output and key == "lock-previous":
                props["lock_previous"] = self.boolean(line)
            else:
                raise self._unknown_key(line, kind)
        raw_name, name = name, as_identifier(name)
        self._distinct(self._variable_names, raw_name, name, head, "variable")
        term_names: dict[str, tuple[str, _Line]] = {}
        for term_line, term in zip(term_lines, terms, strict=True):
            self._distinct(term_names, term_line.value.split()[0], term.name, term_line, "term")
        self._term_lines[name] = term_lines
        # fuzzylite accepts repeated term names (MATLAB's juggler has nine `out1mf`); rules then
        # refer to the last one, which the compiler follows.
        cls = ir.OutputVariable if output else ir.InputVariable
        return cls(name=name, terms=tuple(terms), span=self.span(head), **props)

    def _distinct(
        self, seen: dict[str, tuple[str, _Line]], raw: str, ident: str, line: _Line, what: str
    ) -> None:
        """fuzzylite keeps letters, digits and `_` of a name: two names that differ only in
        the rest (`a-b`, `ab`) would become one; an error naming both. A name repeated as
        written is fuzzylite's business (repeated terms: rules mean the last)."""
        first = seen.get(ident)
        if first is not None and first[0] != raw:
            raise self.error(
                f"{what} names {first[0]!r} (line {first[1].number}) and {raw!r} both become "
                f"the identifier {ident!r}",
                line,
                line.value_column,
                max(len(raw), 1),
                hint="rename one of them: identifiers keep only letters, digits and '_'",
            )
        seen.setdefault(ident, (raw, line))

    def term(self, line: _Line) -> ir.Term:
        parts = line.value.split(maxsplit=2)
        if len(parts) < 2:
            raise self.error(
                "expected 'term: NAME Type [parameters]'",
                line,
                line.value_column,
                max(len(line.value), 1),
            )
        name, fll_kind = parts[0], parts[1]
        kind_column = line.value_column + line.value.index(fll_kind, len(name))
        kind = FLL_NAMES.get(fll_kind)
        if kind is None:
            raise self.error(
                f"unknown term type {fll_kind!r}",
                line,
                kind_column,
                len(fll_kind),
                hint=suggest(fll_kind, FLL_NAMES) or "types: " + ", ".join(sorted(FLL_NAMES)),
            )
        rest = parts[2] if len(parts) > 2 else ""
        rest_column = kind_column + len(fll_kind) + 1
        if len(parts) > 2:
            rest_column = line.value_column + line.value.index(rest, len(name) + len(fll_kind))
        span = self.span(line, line.value_column, len(name))
        ident = as_identifier(name)
        if kind == "function":
            if not rest:
                raise self.error(
                    "a Function term needs a formula", line, kind_column, len(fll_kind)
                )
            from fuzzc.language.formula import parse_formula

            parse_formula(rest, ir.Span(self.file, line.number, rest_column))
            return ir.Term(ident, kind, formula=rest, span=span)
        values = [self.number(line, tok, rest_column + rest.find(tok)) for tok in rest.split()]
        spec = TERM_KINDS[kind]
        if kind == "linear":
            return ir.Term(ident, kind, tuple(values), span=span)
        if kind == "discrete":
            height = 1.0
            if len(values) % 2 == 1:
                height = values.pop()
            if not values:
                raise self.error(
                    "a Discrete term needs x y pairs", line, kind_column, len(fll_kind)
                )
            return ir.Term(ident, kind, tuple(values), height=height, span=span)
        required = len(spec.params)
        allowed = (required, required + 1) if spec.has_height else (required,)
        if len(values) not in allowed:
            expected = " or ".join(str(n) for n in allowed)
            raise self.error(
                f"{fll_kind} takes {expected} parameters ({', '.join(spec.params)}"
                f"{', height' if spec.has_height else ''}), got {len(values)}",
                line,
                rest_column if rest else kind_column,
                len(rest) if rest else len(fll_kind),
            )
        height = values[required] if len(values) > required else 1.0
        return ir.Term(ident, kind, tuple(values[:required]), height=height, span=span)

    # values -----------------------------------------------------------------------------------
    def number(self, line: _Line, token: str, column: int) -> float:
        try:
            return strict_number(token)
        except ValueError:
            raise self.error(
                f"expected a number, found {token!r}", line, column, len(token)
            ) from None

    def numbers(self, line: _Line, count: int) -> list[float]:
        tokens = line.value.split()
        if len(tokens) != count:
            raise self.error(
                f"'{line.key}' takes {count} numbers, got {len(tokens)}",
                line,
                line.value_column,
                max(len(line.value), 1),
            )
        column = line.value_column
        return [self.number(line, t, column + line.value.find(t)) for t in tokens]

    def boolean(self, line: _Line) -> bool:
        if line.value == "true":
            return True
        if line.value == "false":
            return False
        raise self.error(
            f"expected true or false, found {line.value!r}",
            line,
            line.value_column,
            max(len(line.value), 1),
        )

    def norm(self, line: _Line, allowed: tuple[str, ...]) -> str | None:
        value = line.value
        if not value or value == "none":
            return None
        name = _NORM_NAMES.get(value)
        if name is None or name not in allowed:
            choices = [_NORM_FLL[n] for n in allowed]
            raise self.error(
                f"unknown {'s-norm' if allowed is ir.SNORMS else 't-norm'} {value!r}",
                line,
                line.value_column,
                len(value),
                hint=suggest(value, choices) or "one of: " + ", ".join(choices),
            )
        return name

    def defuzzifier(self, line: _Line) -> ir.Defuzzifier | None:
        value = line.value
        if not value or value == "none":
            return None
        parts = value.split(maxsplit=1)
        kind = _DEFUZZIFIERS.get(parts[0])
        if kind is None:
            raise self.error(
                f"unknown defuzzifier {parts[0]!r}",
                line,
                line.value_column,
                len(parts[0]),
                hint=suggest(parts[0], _DEFUZZIFIERS) or "one of: " + ", ".join(_DEFUZZIFIERS),
            )
        parameter = parts[1].strip() if len(parts) > 1 else ""
        column = line.value_column + (value.index(parameter, len(parts[0])) if parameter else 0)
        if kind in ir.WEIGHTED_DEFUZZIFIERS:
            if parameter and parameter not in _TS_TYPES:
                raise self.error(
                    f"unknown weighted defuzzifier type {parameter!r}",
                    line,
                    column,
                    len(parameter),
                    hint="one of: Automatic, TakagiSugeno, Tsukamoto",
                )
            return ir.Defuzzifier(kind, ts_type=_TS_TYPES.get(parameter))
        resolution = 1000
        if parameter:
            try:
                resolution = _count(parameter)
            except ValueError:
                raise self.error(
                    f"expected a resolution (an integer), found {parameter!r}",
                    line,
                    column,
                    len(parameter),
                ) from None
            if resolution < 1:
                raise self.error("the resolution must be at least 1", line, column, len(parameter))
        return ir.Defuzzifier(kind, resolution=resolution)

    def activation(self, line: _Line) -> ir.Activation:
        value = line.value
        if not value or value == "none":
            return ir.Activation("general")
        parts = value.split()
        kind = _ACTIVATIONS.get(parts[0])
        if kind is None:
            raise self.error(
                f"unknown activation {parts[0]!r}",
                line,
                line.value_column,
                len(parts[0]),
                hint=suggest(parts[0], _ACTIVATIONS) or "one of: " + ", ".join(_ACTIVATIONS),
            )
        args = parts[1:]
        column = line.value_column + len(parts[0]) + 1

        def bad(message: str) -> FuzzcError:
            return self.error(message, line, column, max(len(" ".join(args)), 1))

        try:
            if kind in ("general", "proportional"):
                if args:
                    raise bad(f"{parts[0]} takes no parameters")
                return ir.Activation(kind)
            if kind == "threshold":
                if not args:
                    return ir.Activation(kind, comparison=">", threshold=0.0)
                if len(args) != 2 or args[0] not in _COMPARATORS:
                    raise bad("expected a comparison and a threshold, e.g. `Threshold >= 0.5`")
                return ir.Activation(kind, comparison=args[0], threshold=strict_number(args[1]))
            if kind in ("first", "last"):
                if not args:
                    return ir.Activation(kind, count=1, threshold=0.0)
                if len(args) != 2:
                    raise bad(f"expected a rule count and a threshold, e.g. `{parts[0]} 2 0.1`")
                return ir.Activation(kind, count=_count(args[0]), threshold=strict_number(args[1]))
            if not args:
                return ir.Activation(kind, count=1)
            if len(args) != 1:
                raise bad(f"expected a rule count, e.g. `{parts[0]} 2`")
            return ir.Activation(kind, count=_count(args[0]))
        except ValueError:
            raise bad(f"invalid parameters for {parts[0]}: {' '.join(args)!r}") from None

    # rule blocks ------------------------------------------------------------------------------
    def block(self, section: _Section, variables: dict, outputs: set[str]) -> ir.RuleBlock:
        head = section.lines[0]
        props: dict = {
            "description": "",
            "enabled": True,
            "conjunction": None,
            "disjunction": None,
            "implication": None,
            "activation": ir.Activation("general"),
        }
        rules: list[ir.Rule] = []
        for line in section.lines[1:]:
            key = line.key
            if key == "description":
                props["description"] = line.value
            elif key == "enabled":
                props["enabled"] = self.boolean(line)
            elif key == "conjunction":
                props["conjunction"] = self.norm(line, ir.TNORMS)
            elif key == "disjunction":
                props["disjunction"] = self.norm(line, ir.SNORMS)
            elif key == "implication":
                props["implication"] = self.norm(line, ir.TNORMS)
            elif key == "activation":
                props["activation"] = self.activation(line)
            elif key == "rule":
                rules.append(_RuleParser(self, line, variables, outputs).rule())
            else:
                raise self._unknown_key(line, "RuleBlock")
        return ir.RuleBlock(name=head.value, rules=tuple(rules), span=self.span(head), **props)


@dataclass
class _Token:
    text: str
    column: int


class _RuleParser:
    """fuzzylite's Rule.parse + Antecedent.load + Consequent.load, with located errors."""

    def __init__(self, reader: _Reader, line: _Line, variables: dict, outputs: set[str]) -> None:
        self.reader = reader
        self.line = line
        self.variables = variables
        self.outputs = outputs

    def error(self, message: str, token: _Token | None, hint: str | None = None) -> FuzzcError:
        if token is None:
            return self.reader.error(
                message, self.line, self.line.value_column, len(self.line.value), hint
            )
        return self.reader.error(message, self.line, token.column, len(token.text), hint)

    def tokens(self, text: str, column: int, infix: bool) -> list[_Token]:
        found = []
        pattern = re.compile(r"\S+")
        for match in pattern.finditer(text):
            word, start = match.group(), column + match.start()
            if not infix:
                found.append(_Token(word, start))
                continue
            offset = 0
            for piece in _INFIX.split(word):
                if piece:
                    found.append(_Token(piece, start + offset))
                offset += len(piece)
        return found

    def rule(self) -> ir.Rule:
        words = self.tokens(self.line.value, self.line.value_column, infix=False)
        if not words or words[0].text != "if":
            raise self.error("expected 'if' to start the rule", words[0] if words else None)
        then = next((i for i, w in enumerate(words) if w.text == "then"), None)
        if then is None:
            raise self.error("expected 'then' in the rule", words[-1])
        with_ = next((i for i, w in enumerate(words) if w.text == "with" and i > then), None)
        antecedent_words = words[1:then]
        consequent_words = words[then + 1 : with_] if with_ is not None else words[then + 1 :]
        weight = 1.0
        if with_ is not None:
            rest = words[with_ + 1 :]
            if not rest:
                raise self.error("expected the rule weight after 'with'", words[with_])
            if len(rest) > 1:
                raise self.error(f"unexpected {rest[1].text!r} after the weight", rest[1])
            try:
                weight = strict_number(rest[0].text)
            except ValueError:
                raise self.error(
                    f"expected a number as weight, found {rest[0].text!r}", rest[0]
                ) from None
        if not antecedent_words:
            raise self.error("expected an antecedent after 'if'", words[0])
        if not consequent_words:
            raise self.error("expected a consequent after 'then'", words[then])
        antecedent_tokens: list[_Token] = []
        for w in antecedent_words:
            antecedent_tokens.extend(self.tokens(w.text, w.column, infix=True))
        antecedent = self.antecedent(antecedent_tokens)
        consequents = self.consequents(consequent_words)
        named = _RULE_NAME.fullmatch(self.line.comment)
        return ir.Rule(
            antecedent,
            tuple(consequents),
            weight,
            name=named.group(1) if named else None,
            span=self.reader.span(self.line, self.line.value_column, len(self.line.value)),
        )

    def antecedent(self, tokens: list[_Token]) -> ir.Expression:
        # Shunting-yard to postfix with fuzzylite's precedence (and 60 > or 50), parentheses.
        precedence = {"and": 2, "or": 1}
        output: list[_Token | tuple[str, _Token]] = []
        stack: list[_Token] = []
        for token in tokens:
            if token.text in precedence:
                while (
                    stack
                    and stack[-1].text in precedence
                    and precedence[token.text] <= precedence[stack[-1].text]
                ):
                    output.append(("op", stack.pop()))
                stack.append(token)
            elif token.text == "(":
                stack.append(token)
            elif token.text == ")":
                while stack and stack[-1].text != "(":
                    output.append(("op", stack.pop()))
                if not stack:
                    raise self.error("unbalanced ')'", token)
                stack.pop()
            elif _INFIX.fullmatch(token.text):
                raise self.error(f"unexpected {token.text!r} in the antecedent", token)
            else:
                output.append(token)
        while stack:
            top = stack.pop()
            if top.text == "(":
                raise self.error("unbalanced '('", top, hint="add the closing ')'")
            output.append(("op", top))
        # Build propositions from the postfix stream with fuzzylite's state machine.
        stack_nodes: list[ir.Expression] = []
        state = "variable"
        current: dict | None = None
        last: _Token | None = None

        def close() -> None:
            nonlocal current
            if current is not None:
                stack_nodes.append(
                    ir.Proposition(
                        current["variable"],
                        current["term"],
                        tuple(current["hedges"]),
                        current["span"],
                    )
                )
                current = None

        for item in output:
            if isinstance(item, tuple):
                token = item[1]
                if state not in ("variable_or_op",):
                    raise self.error(f"expected a term after 'is', found {token.text!r}", token)
                close()
                if len(stack_nodes) < 2:
                    raise self.error(f"'{token.text}' needs a proposition on each side", token)
                right = stack_nodes.pop()
                left = stack_nodes.pop()
                span = self.reader.span(self.line, token.column, len(token.text))
                stack_nodes.append(
                    ir.And(left, right, span) if token.text == "and" else ir.Or(left, right, span)
                )
                state = "variable_or_op"
                last = token
                continue
            token = item
            last = token
            if state in ("variable", "variable_or_op"):
                variable = self.variables.get(token.text)
                if variable is not None:
                    close()
                    current = {
                        "variable": variable.name,
                        "term": None,
                        "hedges": [],
                        "span": self.reader.span(self.line, token.column, len(token.text)),
                    }
                    state = "is"
                    continue
                if state == "variable":
                    raise self.error(
                        f"unknown variable {token.text!r}",
                        token,
                        hint=_suggest(token.text, self.variables),
                    )
                raise self.error(f"expected a variable, 'and' or 'or', found {token.text!r}", token)
            if state == "is":
                if token.text != "is":
                    raise self.error(f"expected 'is', found {token.text!r}", token)
                state = "hedge_or_term"
                continue
            if state == "hedge_or_term":
                assert current is not None
                if token.text in _HEDGES:
                    current["hedges"].append(token.text)
                    state = "variable_or_op" if token.text == "any" else "hedge_or_term"
                    continue
                variable = self.variables[current["variable"]]
                names = [t.name for t in variable.terms]
                if token.text in names:
                    current["term"] = token.text
                    state = "variable_or_op"
                    continue
                raise self.error(
                    f"unknown term {token.text!r} of variable {variable.name!r}",
                    token,
                    hint=_suggest(token.text, names),
                )
        if state != "variable_or_op":
            raise self.error(
                "expected 'is'" if state == "is" else "expected a hedge or a term", last
            )
        close()
        if len(stack_nodes) != 1:
            raise self.error("expected 'and' or 'or' between propositions", last)
        return stack_nodes[0]

    def consequents(self, words: list[_Token]) -> list[ir.Proposition]:
        result: list[ir.Proposition] = []
        state = "variable"
        current: dict | None = None
        for token in words:
            if state == "variable":
                if token.text not in self.outputs:
                    raise self.error(
                        f"expected an output variable, found {token.text!r}",
                        token,
                        hint=_suggest(token.text, self.outputs),
                    )
                current = {
                    "variable": token.text,
                    "hedges": [],
                    "span": self.reader.span(self.line, token.column, len(token.text)),
                }
                state = "is"
            elif state == "is":
                if token.text != "is":
                    raise self.error(f"expected 'is', found {token.text!r}", token)
                state = "hedge_or_term"
            elif state == "hedge_or_term":
                assert current is not None
                if token.text in _HEDGES:
                    current["hedges"].append(token.text)
                    continue
                variable = self.variables[current["variable"]]
                names = [t.name for t in variable.terms]
                if token.text not in names:
                    raise self.error(
                        f"unknown term {token.text!r} of variable {variable.name!r}",
                        token,
                        hint=_suggest(token.text, names),
                    )
                result.append(
                    ir.Proposition(
                        current["variable"], token.text, tuple(current["hedges"]), current["span"]
                    )
                )
                state = "and"
            elif state == "and":
                if token.text != "and":
                    raise self.error(f"expected 'and' or 'with', found {token.text!r}", token)
                state = "variable"
        if state != "and":
            raise self.error("the consequent is incomplete", words[-1] if words else None)
        return result


def _suggest(name: str, candidates: Iterable[str]) -> str | None:
    return suggest(name, list(candidates))


def read(text: str, file: str = "<string>") -> ir.FuzzySystem:
    """An FLL document as IR; FuzzcError (located) on anything fuzzylite would not accept."""
    return _Reader(text, file).read()


# --------------------------------------------------------------------------------- writer


def _num(value: float) -> str:
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if value == int(value) and abs(value) < 1e15:
        return f"{value:.1f}" if value != 0 else "0.0"
    return repr(value)


def _refuse(message: str, span: ir.Span | None) -> FuzzcError:
    return FuzzcError(f"FLL cannot express {message}", span)


def _refuse_shadowed(term: ir.Term) -> None:
    """fuzzylite reads a name of its formula functions as that function, even where fuzzc reads
    a variable (`0.5 * ge + 1`): such a formula would mean something else there."""
    from fuzzc.language.formula import parse_formula, shadowed_names

    try:
        shadowed = shadowed_names(parse_formula(term.formula or ""))
    except FuzzcError:
        return  # the checker reports formulas that do not parse
    if shadowed:
        raise _refuse(
            f"the formula of {term.name!r}, which reads the variable {shadowed[0]!r}: fuzzylite "
            f"reads that name as its function {shadowed[0]}()",
            term.span,
        )


def _term_line(system: ir.FuzzySystem, term: ir.Term) -> str:
    spec = TERM_KINDS[term.kind]
    if term.kind == "function":
        _refuse_shadowed(term)
        return f"  term: {term.name} Function {term.formula}"
    values = list(term.params)
    if term.kind == "linear" and len(values) != len(system.inputs) + 1:
        raise _refuse(
            f"linear term {term.name!r} with {len(values)} coefficients for "
            f"{len(system.inputs)} inputs",
            term.span,
        )
    if spec.has_height and term.height != 1.0:
        values.append(term.height)
    elif not spec.has_height and term.height != 1.0:
        raise _refuse(f"a height on the {term.kind} term {term.name!r}", term.span)
    numbers = " ".join(_num(v) for v in values)
    return f"  term: {term.name} {spec.fll} {numbers}".rstrip()


def _expression(node: ir.Expression, parent: str | None = None) -> str:
    if isinstance(node, ir.Proposition):
        words = [node.variable, "is", *node.hedges]
        if node.term is not None:
            words.append(node.term)
        return " ".join(words)
    if isinstance(node, ir.Not):
        raise _refuse("NOT around a parenthesised antecedent (write the hedge `not`)", node.span)
    op = "and" if isinstance(node, ir.And) else "or"
    left = _expression(node.left, op)
    right = _expression(node.right, op)
    # Left-associative with `and` above `or`: parenthesise a right operand of the same operator
    # and an `or` inside an `and`, nothing else.
    if isinstance(node.right, ir.And | ir.Or):
        right = f"({right})"
    if op == "and" and isinstance(node.left, ir.Or):
        left = f"({left})"
    text = f"{left} {op} {right}"
    return text


def _rule_line(rule: ir.Rule) -> str:
    if rule.name and not _RULE_NAME.fullmatch(f"name: {rule.name}"):
        raise _refuse(f"the rule name {rule.name!r} in a comment", rule.span)
    if not rule.enabled:
        raise _refuse("a disabled rule", rule.span)
    consequents = " and ".join(
        " ".join([p.variable, "is", *p.hedges, p.term or ""]).strip() for p in rule.consequents
    )
    text = f"  rule: if {_expression(rule.antecedent)} then {consequents}"
    if rule.weight != 1.0:
        text += f" with {_num(rule.weight)}"
    if rule.name:  # fuzzylite has no rule names; a comment keeps them for fuzzc
        text += f"  # name: {rule.name}"
    return text


def _activation(a: ir.Activation) -> str:
    name = _ACTIVATION_FLL[a.kind]
    if a.kind == "threshold":
        return f"{name} {a.comparison or '>'} {_num(a.threshold or 0.0)}"
    if a.kind in ("first", "last"):
        return f"{name} {a.count or 1} {_num(a.threshold or 0.0)}"
    if a.kind in ("highest", "lowest"):
        return f"{name} {a.count or 1}"
    return name


def _check_name(name: str, what: str, span: ir.Span | None) -> None:
    if as_identifier(name) != name:
        raise _refuse(f"the {what} name {name!r} (FLL names are letters, digits and _)", span)


def write(system: ir.FuzzySystem) -> str:
    """The system as FLL text that fuzzylite (and `read`) loads back unchanged."""
    if system.safety:
        # Hard limits change what an agent may do; dropping them silently would be unsafe.
        raise _refuse("safety constraints", system.safety[0].span)
    out = [f"Engine: {system.name}"]
    if system.description:
        out.append(f"  description: {system.description}")
    for variable in system.inputs:
        _check_name(variable.name, "input", variable.span)
        out.append(f"InputVariable: {variable.name}")
        if variable.description:
            out.append(f"  description: {variable.description}")
        out.append(f"  enabled: {str(variable.enabled).lower()}")
        out.append(f"  range: {_num(variable.minimum)} {_num(variable.maximum)}")
        out.append(f"  lock-range: {str(variable.lock_range).lower()}")
        for term in variable.terms:
            _check_name(term.name, "term", term.span)
            out.append(_term_line(system, term))
    for variable in system.outputs:
        _check_name(variable.name, "output", variable.span)
        out.append(f"OutputVariable: {variable.name}")
        if variable.description:
            out.append(f"  description: {variable.description}")
        out.append(f"  enabled: {str(variable.enabled).lower()}")
        out.append(f"  range: {_num(variable.minimum)} {_num(variable.maximum)}")
        out.append(f"  lock-range: {str(variable.lock_range).lower()}")
        out.append(
            f"  aggregation: {_NORM_FLL[variable.aggregation] if variable.aggregation else 'none'}"
        )
        d = variable.defuzzifier
        if d is None:
            out.append("  defuzzifier: none")
        elif d.kind in ir.WEIGHTED_DEFUZZIFIERS:
            ts = _TS_FLL.get(d.ts_type or "")
            if d.ts_type not in (None, "automatic", "takagi_sugeno", "tsukamoto"):
                raise _refuse(f"the weighted defuzzifier type {d.ts_type!r}", variable.span)
            out.append(f"  defuzzifier: {_DEFUZZIFIER_FLL[d.kind]}{' ' + ts if ts else ''}")
        else:
            if d.sampling != "midpoint":
                raise _refuse(
                    f"{d.sampling} sampling of {variable.name!r} (fuzzylite uses midpoints)",
                    variable.span,
                )
            out.append(f"  defuzzifier: {_DEFUZZIFIER_FLL[d.kind]} {d.resolution}")
        out.append(f"  default: {_num(variable.default)}")
        out.append(f"  lock-previous: {str(variable.lock_previous).lower()}")
        for term in variable.terms:
            _check_name(term.name, "term", term.span)
            out.append(_term_line(system, term))
    for block in system.rule_blocks:
        out.append(f"RuleBlock: {block.name}".rstrip())
        if block.description:
            out.append(f"  description: {block.description}")
        out.append(f"  enabled: {str(block.enabled).lower()}")
        out.append(
            f"  conjunction: {_NORM_FLL[block.conjunction] if block.conjunction else 'none'}"
        )
        out.append(
            f"  disjunction: {_NORM_FLL[block.disjunction] if block.disjunction else 'none'}"
        )
        out.append(
            f"  implication: {_NORM_FLL[block.implication] if block.implication else 'none'}"
        )
        out.append(f"  activation: {_activation(block.activation)}")
        for rule in block.rules:
            out.append(_rule_line(rule))
    return "\n".join(out) + "\n"
