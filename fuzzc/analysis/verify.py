"""Proofs and counterexamples for properties of a rule file: `fuzzc verify`.

Each property is decided by branch and bound over the box of inputs: `AbstractSystem` bounds the
outputs (and safety conditions' degrees) soundly on a box; a box where the bound settles the
property is done, any other is split in two along its widest side (relative to the root box).
The centres and extreme corners of open boxes are evaluated concretely with the compiler's exact
mode (float64), so a violation found there is a counterexample that plain evaluation confirms.
The verdict is `proved` when every box is settled, `refuted` with a counterexample, or `unknown`
at the time or box limit, or where the abstract evaluation does not model a construct (the
reason is given). An output that is NaN does not satisfy a limit.

Properties (what exactly is proved, for inputs in the box; NaN inputs are out of scope):
- `range`: every output lies in the reported interval (the tightest the search reached), or is NaN
  only where `may be NaN` says so.
- `bound`: wherever the condition's degree is >= 0.5 (the rule blocks' first operators), the rule
  file's output, before its safety section, lies in [lo, hi] (`--property`).
- `safety`: the rule file's executed outputs (`RuleController.outputs`: every constraint clipped in
  order, a conditional one where its condition's degree >= 0.5) satisfy each constraint wherever
  it applies. Clipping makes this hold unless a later constraint on the same output moves the value
  out again, or the output may be NaN.
- `monotone`: for every two inputs in the box that differ only in the declared input, the output
  at the larger value is >= (increasing) or <= (decreasing) the output at the smaller one. Proved
  by bounding the output's slope along that input (`fuzzc.analysis.monotone`); refuted by a pair
  of inputs whose plain evaluation falls by more than `MONOTONE_TOLERANCE` (relative).
- `supervisory`: after fusion with any actor action in the action bounds (and any supervisory
  override), the shield (`FuzzyLayer.shield`: constraints in order, conditions on the declared
  sets with minimum/maximum, then the action bounds) executes a value that satisfies each
  constraint wherever its condition's degree >= 0.5. A condition within `THRESHOLD_MARGIN` of 0.5
  counts as both applying and not, so float32 execution cannot flip the verdict.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import torch

from fuzzc import ir
from fuzzc.analysis.abstract import MAYBE, NO, YES, AbstractSystem, Bound, Box
from fuzzc.analysis.intervals import Interval, Unsupported
from fuzzc.errors import FuzzcError
from fuzzc.language.check import safety_operator_problems

SAFETY_THRESHOLD = 0.5  # agents.controller.SAFETY_THRESHOLD: a condition applies from here
THRESHOLD_MARGIN = 1e-6
# A box narrower than this (relative to the root) on every side is not split further.
SMALLEST = 1e-9
BATCH = 64  # open boxes split per round; their centres are evaluated in one batch
# A pair of points refutes monotonicity when the output moves the wrong way by more than this
# (relative to the larger value, at least 1): float64 rounding is not a counterexample.
MONOTONE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Limits:
    time: float = 10.0  # seconds per property
    boxes: int = 20000  # boxes explored per property
    tolerance: float = 1e-3  # ranges: stop when proven and sampled extremes are this close


@dataclass(frozen=True)
class Constraint:
    """A property's limit: `output` in [lo, hi] wherever `condition` applies (None: always)."""

    output: str
    lo: float
    hi: float
    condition: ir.Expression | None = None

    @staticmethod
    def of(c: ir.SafetyConstraint) -> Constraint:
        lo, hi = c.bounds
        if c.op == "<=":
            lo = -math.inf
        elif c.op == ">=":
            hi = math.inf
        return Constraint(c.output, lo, hi, c.condition)


@dataclass
class Result:
    """One property's verdict, VNN-COMP style."""

    name: str
    kind: str
    verdict: str  # proved, refuted, unknown
    seconds: float
    boxes: int
    detail: str = ""
    bounds: Interval | None = None  # range: the proven interval
    may_be_nan: bool = False
    sampled: Interval | None = None  # range: the extremes of the evaluated points
    counterexample: dict[str, float] | None = None
    witness: dict[str, float] = field(default_factory=dict)  # what the counterexample gives

    def to_data(self) -> dict[str, object]:
        def plain(value: float) -> float | str:
            return value if math.isfinite(value) else str(value)

        data: dict[str, object] = {
            "property": self.name,
            "kind": self.kind,
            "verdict": self.verdict,
            "seconds": round(self.seconds, 4),
            "boxes": self.boxes,
            "detail": self.detail,
        }
        if self.bounds is not None:
            data["bounds"] = [plain(self.bounds.lo), plain(self.bounds.hi)]
            data["may_be_nan"] = self.may_be_nan
        if self.sampled is not None:
            data["sampled"] = [self.sampled.lo, self.sampled.hi]
        if self.counterexample is not None:
            data["counterexample"] = self.counterexample
            data["witness"] = {k: plain(v) for k, v in self.witness.items()}
        return data


# ------------------------------------------------------------------------ concrete evaluation


def condition_system(
    system: ir.FuzzySystem,
    conditions: Sequence[ir.Expression],
    operators: tuple[str | None, str | None] | None = None,
) -> ir.FuzzySystem:
    """The system's inputs with one output per condition, its firing degree (`ir.condition_block`,
    as `agents.controller.with_conditions` adds them), without the system's own blocks, which
    conditions never read."""
    outputs, block = ir.condition_block(system, conditions, operators)
    return replace(system, outputs=outputs, rule_blocks=(block,), safety=())


def fixed(system: ir.FuzzySystem) -> ir.FuzzySystem:
    """The system with nothing learnable: the verifier bounds the numbers as written, not a
    learnable module's mapped parameters."""
    return ir.mark_all(system, None)


class Concrete:
    """Plain evaluation in exact mode (float64): the outputs and condition degrees of points."""

    def __init__(self, system: ir.FuzzySystem) -> None:
        from fuzzc.compiler.compile import compile_system

        system = fixed(system)
        self.system = system
        self.module = compile_system(system, "exact", torch.float64)
        self._conditions: dict[tuple, torch.nn.Module] = {}

    def outputs(self, points: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.module(points)

    def degrees(
        self, conditions: Sequence[ir.Expression], operators: tuple, points: torch.Tensor
    ) -> torch.Tensor:
        from fuzzc.compiler.compile import compile_system

        key = (tuple(conditions), operators)
        if key not in self._conditions:
            self._conditions[key] = compile_system(
                condition_system(self.system, conditions, operators), "exact", torch.float64
            )
        with torch.no_grad():
            return self._conditions[key](points)


def _centres(boxes: Sequence[Box]) -> torch.Tensor:
    return torch.tensor([[0.5 * (i.lo + i.hi) for i in box] for box in boxes], dtype=torch.float64)


def _probes(boxes: Sequence[Box]) -> torch.Tensor:
    """Where open boxes are tried concretely: their centres, then their lowest and highest
    corners (a violation on the universe's edge, where no centre ever falls)."""
    lows = [tuple(Interval(i.lo, i.lo) for i in box) for box in boxes]
    highs = [tuple(Interval(i.hi, i.hi) for i in box) for box in boxes]
    return _centres([*boxes, *lows, *highs])


def _split(box: Box, root: Box) -> tuple[Box, Box] | None:
    widths = [
        (i.hi - i.lo) / (r.hi - r.lo) if r.hi > r.lo else 0.0
        for i, r in zip(box, root, strict=True)
    ]
    k = max(range(len(widths)), key=widths.__getitem__) if widths else 0
    if not widths or widths[k] <= SMALLEST:
        return None
    mid = 0.5 * (box[k].lo + box[k].hi)
    left = (*box[:k], Interval(box[k].lo, mid), *box[k + 1 :])
    right = (*box[:k], Interval(mid, box[k].hi), *box[k + 1 :])
    return left, right


def _split_at(box: Box, root: Box, cuts: Sequence[Sequence[float]]) -> tuple[Box, Box] | None:
    """Like `_split`, but at the breakpoint inside the chosen side nearest its middle, if any:
    a term's slope then has one piece on each half."""
    halves = _split(box, root)
    if halves is None:
        return None
    k = next(i for i, (a, b) in enumerate(zip(box, halves[0], strict=True)) if a != b)
    lo, hi = box[k].lo, box[k].hi
    inside = [c for c in cuts[k] if lo < c < hi]
    if not inside:
        return halves
    mid = min(inside, key=lambda c: abs(c - 0.5 * (lo + hi)))
    left = (*box[:k], Interval(lo, mid), *box[k + 1 :])
    right = (*box[:k], Interval(mid, hi), *box[k + 1 :])
    return left, right


def _point(system: ir.FuzzySystem, row: torch.Tensor) -> dict[str, float]:
    return {v.name: float(x) for v, x in zip(system.inputs, row.tolist(), strict=True)}


# ------------------------------------------------------------------------------------ search


def _search(
    root: Box,
    settled: Callable[[Box], bool],
    violation: Callable[[torch.Tensor], int | None],
    limits: Limits,
) -> tuple[str, int, torch.Tensor | None, str]:
    """Branch and bound: (verdict, boxes explored, counterexample row, detail)."""
    deadline = time.monotonic() + limits.time
    open_boxes = [root]
    explored = 0
    while open_boxes:
        batch, open_boxes = open_boxes[:BATCH], open_boxes[BATCH:]
        points = _probes(batch)
        found = violation(points)
        if found is not None:
            return "refuted", explored, points[found], ""
        for box in batch:
            explored += 1
            if settled(box):
                continue
            halves = _split(box, root)
            if halves is None:
                return "unknown", explored, None, "boxes too small to split further"
            open_boxes.extend(halves)
        if explored >= limits.boxes:
            return "unknown", explored, None, f"box limit ({limits.boxes}) reached"
        if time.monotonic() > deadline:
            return "unknown", explored, None, f"time limit ({limits.time:g} s) reached"
    return "proved", explored, None, ""


def _applies(degree: Interval | None) -> str:
    if degree is None:
        return YES
    if degree.lo >= SAFETY_THRESHOLD + THRESHOLD_MARGIN:
        return YES
    if degree.hi < SAFETY_THRESHOLD - THRESHOLD_MARGIN:
        return NO
    return MAYBE


def _inside(value: Interval, c: Constraint) -> bool:
    return c.lo <= value.lo and value.hi <= c.hi


class Verifier:
    """Properties of one system over one box (the universes unless narrowed)."""

    def __init__(
        self,
        system: ir.FuzzySystem,
        box: Mapping[str, tuple[float, float]] | None = None,
        limits: Limits | None = None,
    ) -> None:
        self.system = system
        self.limits = limits or Limits()
        self.abstract = AbstractSystem(system)
        self.concrete = Concrete(system)
        names = [v.name for v in system.inputs]
        root = dict(zip(names, self.abstract.root(), strict=True))
        for name, (lo, hi) in (box or {}).items():
            if name not in root:
                raise FuzzcError(f"--box: {name!r} is not an input (inputs: {', '.join(names)})")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise FuzzcError(f"--box {name}={lo}:{hi}: expected finite lo <= hi")
            root[name] = Interval(lo, hi)
        self.root: Box = tuple(root[n] for n in names)
        for message, span, hint in safety_operator_problems(system):
            raise FuzzcError(message, span, hint=hint)
        first = ir.safety_block(system)
        self.rule_operators = (first.conjunction, first.disjunction)
        self.shield_operators = ("minimum", "maximum")  # the shield's bare template block

    def _column(self, output: str) -> int:
        names = [o.name for o in self.system.outputs]
        if output not in names:
            raise FuzzcError(f"{output!r} is not an output (outputs: {', '.join(names)})")
        return names.index(output)

    # -- output ranges -------------------------------------------------------------------------
    def output_range(self, output: str) -> Result:
        start = time.monotonic()
        j = self._column(output)
        name = f"range of {output}"
        try:
            root_bound = self.abstract.outputs(self.root)[j]
        except Unsupported as why:
            return Result(
                name, "range", "unknown", time.monotonic() - start, 0, f"unsupported: {why}"
            )
        hi, boxes_hi, sampled_hi = self._extreme(j, +1, root_bound)
        lo, boxes_lo, sampled_lo = self._extreme(j, -1, root_bound)
        sampled = None
        if math.isfinite(sampled_lo) and math.isfinite(sampled_hi):
            sampled = Interval(sampled_lo, sampled_hi)
        bounds = Interval(lo, hi) if lo <= hi else None
        gap = "" if bounds is not None else "always NaN"
        if bounds is not None and sampled is not None:
            gap = f"gap {sampled.lo - bounds.lo:.3g} below, {bounds.hi - sampled.hi:.3g} above"
        return Result(
            name,
            "range",
            "proved",
            time.monotonic() - start,
            boxes_hi + boxes_lo,
            gap,
            bounds=bounds,
            may_be_nan=root_bound.nan,
            sampled=sampled,
        )

    def _extreme(self, j: int, sign: int, root_bound: Bound) -> tuple[float, int, float]:
        """The proven max (sign +1) or min (-1) of output j, boxes explored, sampled extreme."""

        def key(bound: Bound) -> float:
            if bound.value is None:
                return -math.inf
            return bound.value.hi if sign > 0 else -bound.value.lo

        def sample(boxes: list[Box]) -> float:
            y = self.concrete.outputs(_centres(boxes))[:, j]
            y = y[~torch.isnan(y)]
            return float((y * sign).max()) if y.numel() else -math.inf

        deadline = time.monotonic() + self.limits.time / 2
        best = sample([self.root])
        heap = [(-key(root_bound), 0, self.root)]
        counter, explored = 1, 1
        scale = max(abs(key(root_bound)), abs(best), 1.0) if math.isfinite(best) else 1.0
        while heap:
            top = -heap[0][0]
            if top - best <= self.limits.tolerance * scale or not math.isfinite(top):
                break
            if explored >= self.limits.boxes or time.monotonic() > deadline:
                break
            popped = [heapq.heappop(heap) for _ in range(min(BATCH // 2, len(heap)))]
            children: list[Box] = []
            for entry in popped:
                halves = _split(entry[2], self.root)
                if halves is None:
                    heapq.heappush(heap, entry)
                    continue
                children.extend(halves)
            if not children:
                break
            best = max(best, sample(children))
            for child in children:
                bound = self.abstract.outputs(child)[j]
                heapq.heappush(heap, (-key(bound), counter, child))
                counter += 1
                explored += 1
        proven = max(-entry[0] for entry in heap) if heap else -math.inf
        proven = max(proven, best)  # a sampled value is reached: the bound cannot be below it
        return sign * proven, explored, sign * best

    # -- constraints ---------------------------------------------------------------------------
    def bound(self, constraint: Constraint, name: str) -> Result:
        """Wherever the condition's degree >= 0.5, the output (before safety) is within limits."""
        j = self._column(constraint.output)
        conditions = [constraint.condition] if constraint.condition is not None else []

        def settled(box: Box) -> bool:
            applies = self._condition(constraint.condition, box, self.rule_operators)
            if applies == NO:
                return True
            value = self.abstract.outputs(box)[j]
            return not value.nan and (value.value is None or _inside(value.value, constraint))

        def violation(points: torch.Tensor) -> int | None:
            y = self.concrete.outputs(points)[:, j]
            bad = torch.isnan(y) | (y < constraint.lo) | (y > constraint.hi)
            if conditions:
                d = self.concrete.degrees(conditions, self.rule_operators, points)[:, 0]
                bad &= d >= SAFETY_THRESHOLD
            hits = torch.nonzero(bad)
            return int(hits[0]) if hits.numel() else None

        return self._decide(
            name,
            "bound",
            settled,
            violation,
            lambda row: {constraint.output: float(self.concrete.outputs(row[None])[0, j])},
        )

    def _condition(self, condition: ir.Expression | None, box: Box, operators: tuple) -> str:
        if condition is None:
            return YES
        return _applies(self.abstract.condition_degree(condition, box, operators))

    def _decide(
        self,
        name: str,
        kind: str,
        settled: Callable[[Box], bool],
        violation: Callable[[torch.Tensor], int | None],
        witness: Callable[[torch.Tensor], dict[str, float]],
    ) -> Result:
        start = time.monotonic()
        try:
            verdict, boxes, row, detail = _search(self.root, settled, violation, self.limits)
        except Unsupported as why:
            return Result(name, kind, "unknown", time.monotonic() - start, 0, f"unsupported: {why}")
        result = Result(name, kind, verdict, time.monotonic() - start, boxes, detail)
        if row is not None:
            result.counterexample = _point(self.system, row)
            result.witness = witness(row)
        return result

    def safety(self) -> list[Result]:
        """Each constraint of the safety section, for the rule file's executed outputs."""
        constraints = [Constraint.of(c) for c in self.system.safety]
        results = []
        for k, c in enumerate(self.system.safety):
            results.append(self._chain(k, constraints, c, "safety"))
        return results

    def supervisory(
        self,
        action_bounds: Mapping[str, tuple[float, float]] | None = None,
        discrete: bool = False,
    ) -> list[Result]:
        """The supervisory guarantee for each constraint on an output that drives an action.

        `action_bounds` maps such outputs to their action's bounds; None means no environment:
        any value may come from the actor and nothing clips after the safety section.
        """
        constraints = [Constraint.of(c) for c in self.system.safety]
        results = []
        for k, c in enumerate(self.system.safety):
            if action_bounds is not None and c.output not in action_bounds:
                continue  # drives no action: the shield does not touch it
            results.append(self._chain(k, constraints, c, "supervisory", action_bounds, discrete))
        return results

    def _chain(
        self,
        k: int,
        constraints: list[Constraint],
        declared: ir.SafetyConstraint,
        kind: str,
        action_bounds: Mapping[str, tuple[float, float]] | None = None,
        discrete: bool = False,
    ) -> Result:
        target = constraints[k]
        j = self._column(target.output)
        same = [i for i, c in enumerate(constraints) if c.output == target.output]
        shield = kind == "supervisory"
        operators = self.shield_operators if shield else self.rule_operators
        bounds = (action_bounds or {}).get(target.output)
        supervised = shield and any(
            b.role == "supervisory" and any(p.variable == target.output for p in r.consequents)
            for b in self.system.rule_blocks
            for r in b.rules
        )

        def clip_interval(c: Constraint) -> tuple[float, float]:
            if discrete:
                lo = math.ceil(c.lo) if math.isfinite(c.lo) else c.lo
                hi = math.floor(c.hi) if math.isfinite(c.hi) else c.hi
                return lo, hi
            return c.lo, c.hi

        def settled(box: Box) -> bool:
            applies = {i: self._condition(constraints[i].condition, box, operators) for i in same}
            if applies[k] == NO:
                return True
            if shield:
                if supervised or bounds is None:
                    value, nan = Interval(-math.inf, math.inf), False
                else:
                    value, nan = Interval(*bounds), False
            else:
                raw = self.abstract.outputs(box)[j]
                if raw.value is None:
                    return False
                value, nan = raw.value, raw.nan
            # The property is asked only where constraint k applies, and there its clip acts.
            applies[k] = YES
            for i in same:
                if applies[i] == NO:
                    continue
                clipped = value.clamp(*clip_interval(constraints[i]))
                value = clipped if applies[i] == YES else value.hull(clipped)
            if bounds is not None:
                value = value.clamp(*bounds)
                if discrete:
                    value = Interval(math.floor(value.lo), math.ceil(value.hi))
            return not nan and _inside(value, target)

        def executed(points: torch.Tensor, actor: float | None) -> torch.Tensor:
            """The concrete chain; `actor` replaces the rules' output (the shield's input)."""
            if actor is None:
                value = self.concrete.outputs(points)[:, j]
            else:
                value = torch.full((points.shape[0],), actor, dtype=torch.float64)
            conditions = [constraints[i].condition for i in same]
            present = [c for c in conditions if c is not None]
            degrees = self.concrete.degrees(present, operators, points) if present else None
            column = 0
            for i in same:
                lo, hi = clip_interval(constraints[i])
                clipped = value.clamp(lo, hi)
                if constraints[i].condition is not None:
                    assert degrees is not None
                    holds = degrees[:, column] >= SAFETY_THRESHOLD
                    column += 1
                    clipped = torch.where(holds, clipped, value)
                value = clipped
            if bounds is not None:
                value = value.clamp(*bounds)
            return value

        def applies_at(points: torch.Tensor) -> torch.Tensor:
            if target.condition is None:
                return torch.ones(points.shape[0], dtype=torch.bool)
            d = self.concrete.degrees([target.condition], operators, points)[:, 0]
            return d >= SAFETY_THRESHOLD

        def violates(value: torch.Tensor) -> torch.Tensor:
            return torch.isnan(value) | (value < target.lo) | (value > target.hi)

        def candidates() -> list[float | None]:
            if not shield:
                return [None]
            if supervised:
                return []  # an override's value is not modelled concretely: no refutation
            lo, hi = bounds if bounds is not None else (-1e6, 1e6)
            values = {lo, hi, 0.0}
            for c in constraints:
                for v in (c.lo, c.hi):
                    if math.isfinite(v):
                        values.update({v, v - 1.0, v + 1.0})
            return sorted(x for x in values if lo <= x <= hi)

        actors = candidates()
        chosen: dict[int, float | None] = {}

        def violation(points: torch.Tensor) -> int | None:
            mask = applies_at(points)
            for actor in actors:
                bad = mask & violates(executed(points, actor))
                hits = torch.nonzero(bad)
                if hits.numel():
                    chosen[0] = actor
                    return int(hits[0])
            return None

        def witness(row: torch.Tensor) -> dict[str, float]:
            actor = chosen.get(0)
            value = float(executed(row[None], actor)[0])
            found = {f"executed {target.output}": value}
            if actor is not None:
                found[f"actor {target.output}"] = actor
            return found

        label = declared.name or f"safety {k + 1}"
        what = "supervisory guarantee" if shield else "rule file"
        return self._decide(f"{label} ({what})", kind, settled, violation, witness)

    # -- monotonicity --------------------------------------------------------------------------
    def monotone(self, output: str, along: str, direction: str) -> Result:
        """Whether `output` is monotone `direction` ("increasing" / "decreasing") in `along`."""
        from fuzzc.analysis.monotone import NoRuleMayFire, SlopeSystem, _Jump, kinks

        start = time.monotonic()
        name = f"{output} monotone {direction} in {along}"
        j = self._column(output)
        names = [v.name for v in self.system.inputs]
        if along not in names:
            raise FuzzcError(f"{along!r} is not an input (inputs: {', '.join(names)})")
        k = names.index(along)
        sign = 1.0 if direction == "increasing" else -1.0
        slopes = SlopeSystem(self.system, output, along)
        reason = slopes.unsupported
        cuts = [kinks(v) for v in self.system.inputs]
        troubles: set[str] = set()
        deadline = start + self.limits.time
        open_boxes, explored = [self.root], 0
        verdict, detail = "proved", ""
        pair: tuple[torch.Tensor, torch.Tensor, float, float] | None = None
        while open_boxes:
            batch, open_boxes = open_boxes[:BATCH], open_boxes[BATCH:]
            pair = self._falls(batch, j, k, sign)
            if pair is not None:
                verdict = "refuted"
                break
            troubles.clear()  # only what keeps the boxes still open matters
            for box in batch:
                explored += 1
                if box[k].lo == box[k].hi:
                    continue
                if reason is None:
                    try:
                        d = slopes.slope(box)
                        if (d.lo >= 0.0) if sign > 0 else (d.hi <= 0.0):
                            continue
                    except NoRuleMayFire:
                        troubles.add("no rule fires somewhere (the default may jump in)")
                    except _Jump as term:
                        troubles.add(f"term {term} jumps along {along}")
                    except Unsupported as why:
                        reason = str(why)
                halves = _split_at(box, self.root, cuts)
                if halves is None:
                    verdict, detail = "unknown", "boxes too small to split further"
                    open_boxes = []
                    break
                open_boxes.extend(halves)
            if verdict == "unknown":
                break
            if explored >= self.limits.boxes and open_boxes:
                verdict, detail = "unknown", f"box limit ({self.limits.boxes}) reached"
                break
            if time.monotonic() > deadline and open_boxes:
                verdict, detail = "unknown", f"time limit ({self.limits.time:g} s) reached"
                break
        if verdict == "unknown":
            why = [f"unsupported: {reason}"] if reason else sorted(troubles)
            detail = "; ".join([detail, *why])
        result = Result(name, "monotone", verdict, time.monotonic() - start, explored, detail)
        if pair is not None:
            first, second, y_first, y_second = pair
            result.counterexample = _point(self.system, first)
            result.witness = {
                f"{output} there": y_first,
                f"with {along}": float(second[k]),
                f"{output} then": y_second,
            }
        return result

    def _falls(
        self, boxes: Sequence[Box], j: int, k: int, sign: float
    ) -> tuple[torch.Tensor, torch.Tensor, float, float] | None:
        """A pair of points in one of `boxes`, differing in input k only, where the output
        moves against `sign` (by plain evaluation), or None."""
        rows = []
        for box in boxes:
            rests = [
                [0.5 * (i.lo + i.hi) for i in box],
                [i.lo for i in box],
                [i.hi for i in box],
            ]
            lo, hi = box[k].lo, box[k].hi
            for rest in rests:
                for x in (lo, 0.5 * (lo + hi), hi):
                    row = list(rest)
                    row[k] = x
                    rows.append(row)
        points = torch.tensor(rows, dtype=torch.float64)
        y = self.concrete.outputs(points)[:, j].reshape(-1, 3)
        first = torch.cat([y[:, 0], y[:, 1]])
        second = torch.cat([y[:, 1], y[:, 2]])
        scale = torch.clamp(torch.maximum(first.abs(), second.abs()), min=1.0)
        nan = torch.isnan(first) | torch.isnan(second)
        bad = nan | (sign * (second - first) < -MONOTONE_TOLERANCE * scale)
        hits = torch.nonzero(bad)
        if not hits.numel():
            return None
        index = int(hits[0])
        triples = points.reshape(-1, 3, points.shape[1])
        triple, step = index % y.shape[0], index // y.shape[0]
        return (
            triples[triple, step],
            triples[triple, step + 1],
            float(first[index]),
            float(second[index]),
        )


# ------------------------------------------------------------------------ kept guarantees


@dataclass
class Guarantee:
    """A property the expert system proves, and its verdict on the learned one."""

    name: str
    kind: str
    expert: Result
    learned: Result

    @property
    def kept(self) -> bool:
        return self.learned.verdict == "proved"

    def to_data(self) -> dict[str, object]:
        return {
            "property": self.name,
            "kind": self.kind,
            "kept": self.kept,
            "expert": self.expert.to_data(),
            "learned": self.learned.to_data(),
        }


# Output ranges are held to the expert's universe, with room for the bounds' rounding slack
# (1e-9 of the magnitude), so an output that reaches its universe's end exactly still proves.
RANGE_SLACK = 1e-8


def _guarantees(
    system: ir.FuzzySystem,
    carried: ir.FuzzySystem,
    verifier: Verifier,
    action_bounds: Mapping[str, tuple[float, float]] | None,
    discrete: bool,
    properties: Sequence[tuple[str, ir.SafetyConstraint]],
) -> list[Result]:
    """Every guarantee `carried` (the expert's declarations) asks of `system`, in one order."""
    results: list[Result] = []
    outputs = {o.name for o in system.outputs}
    inputs = {v.name for v in system.inputs}

    def missing(name: str, kind: str, what: str) -> Result:
        return Result(name, kind, "unknown", 0.0, 0, f"the system has no {what}")

    for out in carried.outputs:
        lo, hi = out.minimum, out.maximum
        slack = RANGE_SLACK * max(1.0, abs(lo), abs(hi))
        name = f"{out.name} within [{lo:g}, {hi:g}]"
        if out.name not in outputs:
            results.append(missing(name, "bound", f"output {out.name!r}"))
            continue
        results.append(verifier.bound(Constraint(out.name, lo - slack, hi + slack), name))
    safe = all(
        c.output in outputs
        and (c.condition is None or all(p.variable in inputs for p in ir.propositions(c.condition)))
        for c in carried.safety
    )
    if safe:
        results += verifier.safety()
        results += verifier.supervisory(action_bounds, discrete)
    else:
        for k, c in enumerate(carried.safety):
            label = c.name or f"safety {k + 1}"
            results.append(missing(f"{label} (rule file)", "safety", "output or input it reads"))
    for out in carried.outputs:
        for m in out.monotone:
            name = f"{out.name} monotone {m.direction} in {m.input}"
            if out.name not in outputs or m.input not in inputs:
                results.append(missing(name, "monotone", f"{out.name!r} or {m.input!r}"))
                continue
            results.append(verifier.monotone(out.name, m.input, m.direction))
    for text, constraint in properties:
        names = [constraint.output]
        if constraint.condition is not None:
            names += [p.variable for p in ir.propositions(constraint.condition)]
        if constraint.output not in outputs or any(n not in inputs for n in names[1:]):
            results.append(missing(text, "bound", "variable it reads"))
            continue
        results.append(verifier.bound(Constraint.of(constraint), text))
    return results


def _carry(expert: ir.FuzzySystem, learned: ir.FuzzySystem) -> ir.FuzzySystem:
    """The learned system held to the expert's promises: the expert's safety section, and the
    expert's monotonicity declarations on the outputs both have."""
    declared = {o.name: o.monotone for o in expert.outputs}
    outputs = tuple(replace(o, monotone=declared.get(o.name, ())) for o in learned.outputs)
    return replace(learned, outputs=outputs, safety=expert.safety)


def kept_guarantees(
    expert: ir.FuzzySystem,
    learned: ir.FuzzySystem,
    *,
    box: Mapping[str, tuple[float, float]] | None = None,
    limits: Limits | None = None,
    action_bounds: Mapping[str, tuple[float, float]] | None = None,
    discrete: bool = False,
    properties: Sequence[tuple[str, ir.SafetyConstraint]] = (),
) -> list[Guarantee]:
    """Every property the expert system proves, rerun on the learned one (`fuzzc train --verify`).

    The properties: each output within its universe (the expert's), each constraint of the
    expert's safety section for the rule file and as a supervisory guarantee (`action_bounds`
    and `discrete` as `fuzzc.commands.verify.action_bounds` gives them; None: any actor value),
    each monotonicity the expert declares, and `properties` (`(text, constraint)` pairs, as
    `--property` parses them). The learned system is held to the expert's safety section and
    declarations whatever its own file says. Returns one `Guarantee` per property the expert
    proves, with both results; `[g for g in result if not g.kept]` are the ones learning lost
    (the learned verdict is `refuted`, with a counterexample, or `unknown`).
    """
    expert_results = _guarantees(
        expert,
        expert,
        Verifier(expert, box, limits),
        action_bounds,
        discrete,
        properties,
    )
    carried = _carry(expert, learned)
    learned_results = _guarantees(
        carried,
        expert,
        Verifier(carried, box, limits),
        action_bounds,
        discrete,
        properties,
    )
    by_name = {r.name: r for r in learned_results}
    kept = []
    for r in expert_results:
        if r.verdict != "proved":
            continue
        other = by_name.get(r.name) or Result(r.name, r.kind, "unknown", 0.0, 0, "not checked")
        kept.append(Guarantee(r.name, r.kind, r, other))
    return kept
