"""How a compiled module stores the parameters of terms and rules, and maps them to their values.

Parameters are stored unconstrained and mapped on every forward pass (softplus for widths, a
chain of positive offsets for ordered knots, a sigmoid inside the learning bounds), so gradient
steps can never produce an invalid term. Both inference engines (exact and smooth) read terms
through `TermParameters` and `map_parameters`.

Two rules keep a learnable file's own numbers exact until learning moves them:

- knots that coincide in the file (a shoulder `trapezoid(0, 0, 1, 3)`, a knot on a declared lower
  bound) are `TIED`: the gap between them is exactly zero and stays zero, so a shoulder stays a
  shoulder while it moves (the gap has no parameter, hence no gradient, never a NaN);
- while a term's stored values are bitwise those compiled from the file, it reads the file's
  values themselves (in the module's dtype), not their round trip through the mapping, with the
  mapping's gradient (`exact_until_moved`). So an untrained learnable module computes exactly
  what the fixed one computes, and exports back to the same text.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from fuzzc import ir
from fuzzc.terms import parameter_names

# Parameter roles (how the unconstrained value maps to the constrained one).
FREE, POSITIVE, LOCATION, UNIT = "free", "positive", "location", "unit"
# An ordered knot equal to the one before it (or, the first, to a declared lower bound): no gap.
TIED = "tied"

_ROLES: dict[str, tuple[str, ...]] = {
    "triangle": (LOCATION,) * 3,
    "trapezoid": (LOCATION,) * 4,
    "rectangle": (LOCATION,) * 2,
    "gaussian": (LOCATION, POSITIVE),
    "gaussian_product": (LOCATION, POSITIVE, LOCATION, POSITIVE),
    "bell": (LOCATION, POSITIVE, POSITIVE),  # a slope <= 0 turns the bell inside out
    "sigmoid": (LOCATION, FREE),
    "sigmoid_difference": (LOCATION, FREE, FREE, LOCATION),
    "sigmoid_product": (LOCATION, FREE, FREE, LOCATION),
    "s_shape": (LOCATION, LOCATION),
    "z_shape": (LOCATION, LOCATION),
    "pi_shape": (LOCATION,) * 4,
    "ramp": (LOCATION, LOCATION),
    "cosine": (LOCATION, POSITIVE),
    "concave": (LOCATION, LOCATION),
    "spike": (LOCATION, POSITIVE),
    "binary": (LOCATION, "fixed"),  # the direction only says which side: it never learns
    "arc": (LOCATION, LOCATION),
    "semi_ellipse": (LOCATION, LOCATION),
    "constant": (LOCATION,),
}
# Kinds whose location parameters are knots that must stay in order.
_ORDERED = frozenset(
    {"triangle", "trapezoid", "rectangle", "s_shape", "z_shape", "pi_shape", "semi_ellipse"}
)
_GAP = 1e-3  # smallest starting gap between knots, as a fraction of the span
_SLACK = 0.01  # how far the universe is widened when it bounds the learning of a term
_EDGE = 1e-3  # how far inside its bounds a sigmoid-mapped value starts, as a fraction


def _inside(p: float) -> float:
    """A fraction of the bounds for the sigmoid: kept exactly when strictly inside (so learned
    values survive export and recompiling), moved _EDGE inside when on or beyond a bound."""
    return p if 0.0 < p < 1.0 else min(max(p, _EDGE), 1 - _EDGE)


def _softplus_inverse(y: float) -> float:
    return y + math.log(-math.expm1(-y))


def _logit(p: float) -> float:
    return math.log(p) - math.log1p(-p)


def safe_key(name: str) -> str:
    """A name usable as an nn.Module attribute: '.' becomes '_', clashes get a trailing '_'."""
    key = name.replace(".", "_") or "_"
    while hasattr(nn.Module, key) or key in ("T_destination", "dump_patches"):
        key += "_"
    return key


class Namespace(nn.Module):
    """A plain container so that parameter names read like the system's structure."""

    def forward(self, *args: Any) -> None:  # pragma: no cover - never called
        raise RuntimeError("a namespace is not callable")


# ------------------------------------------------------------------------ term parameters


@dataclass(frozen=True)
class TermSpec:
    """How one term's parameters are stored and mapped (decided once, at compile time)."""

    group: str  # "inputs" | "outputs"
    variable: str
    term: str
    kind: str
    names: tuple[str, ...]
    roles: tuple[str, ...]  # per parameter; "fixed" for buffers inside a learnable term
    chain: tuple[int, ...]  # indices of ordered knots (cumulative offsets), may be empty
    lower: float
    upper: float
    learnable: bool


def term_spec(
    system: ir.FuzzySystem,
    group: str,
    variable: ir.InputVariable | ir.OutputVariable,
    term: ir.Term,
) -> TermSpec:
    learn = system.term_learn(variable, term)
    inputs = tuple(v.name for v in system.inputs)
    names = parameter_names(term.kind, len(term.params), inputs)
    if term.kind == "discrete":
        # x's are ordered knots; y's stay free (a sigmoid could never start at exactly 0 or 1).
        roles = tuple(LOCATION if i % 2 == 0 else FREE for i in range(len(term.params)))
    elif term.kind == "linear":
        roles = (FREE,) * len(term.params)
    elif term.kind == "function":
        roles = ()
    else:
        roles = _ROLES[term.kind]
    values = term.params
    bounds = learn.bounds or (variable.minimum, variable.maximum)
    locations = [v for v, r in zip(values, roles, strict=True) if r == LOCATION]
    lower = min([bounds[0], *locations])
    upper = max([bounds[1], *locations])
    if learn.bounds is None and math.isfinite(upper - lower):
        # The universe is a natural limit, not a hard one: a little slack keeps sets that sit on
        # its edges (a gaussian centred on the minimum) exactly where they are at the start.
        lower, upper = lower - _SLACK * (upper - lower), upper + _SLACK * (upper - lower)
    chain: tuple[int, ...] = ()
    if learn.enabled and (term.kind in _ORDERED or term.kind == "discrete"):
        knots = tuple(i for i, r in enumerate(roles) if r == LOCATION)
        if all(values[a] <= values[b] for a, b in zip(knots, knots[1:], strict=False)):
            chain = knots
    bounded = math.isfinite(lower) and math.isfinite(upper) and upper > lower
    final_roles = []
    for i, (v, r) in enumerate(zip(values, roles, strict=True)):
        # A value the mapping cannot represent (a negative width, y above 1) stays free.
        if (r == POSITIVE and not v > 0) or (r == UNIT and not 0 <= v <= 1) or not math.isfinite(v):
            r = FREE if r != "fixed" else r
        if chain and i in chain:
            position = chain.index(i)
            previous = values[chain[position - 1]] if position else (lower if bounded else None)
            if previous is not None and v == previous:
                r = TIED
        final_roles.append(r)
    return TermSpec(
        group,
        variable.name,
        term.name,
        term.kind,
        names,
        tuple(final_roles),
        chain,
        lower,
        upper,
        learn.enabled and bool(values),
    )


def is_bounded(spec: TermSpec) -> bool:
    return math.isfinite(spec.lower) and math.isfinite(spec.upper) and spec.upper > spec.lower


def unconstrained(spec: TermSpec, values: Sequence[float]) -> list[float]:
    """The stored values for a term's parameters (the inverse of `TermParameters.constrained`)."""
    if not spec.learnable:
        return list(values)
    raw = list(values)
    span = spec.upper - spec.lower if is_bounded(spec) else 0.0
    if spec.chain:
        knots = [values[i] for i in spec.chain]
        if is_bounded(spec):
            gaps = [knots[0] - spec.lower]
            gaps += [b - a for a, b in zip(knots, knots[1:], strict=False)]
            # The last gap is the softmax's reference (logit 0): a last knot on a declared upper
            # bound starts that small gap inside it (the only knot that does).
            last = spec.upper - knots[-1]
            reference = last if last > 0 else _GAP * span
            for i, g in zip(spec.chain, gaps, strict=True):
                # A tied knot's gap is exactly zero and has no parameter: 0 is stored, unread.
                raw[i] = 0.0 if spec.roles[i] == TIED else math.log(g) - math.log(reference)
        else:
            raw[spec.chain[0]] = knots[0]
            for i, a, b in zip(spec.chain[1:], knots, knots[1:], strict=False):
                raw[i] = 0.0 if spec.roles[i] == TIED else _softplus_inverse(b - a)
    for i, (v, role) in enumerate(zip(values, spec.roles, strict=True)):
        if i in spec.chain:
            continue
        if role == POSITIVE:
            raw[i] = _softplus_inverse(v)
        elif role == LOCATION and is_bounded(spec):
            p = (v - spec.lower) / span
            raw[i] = _logit(_inside(p))
        elif role == UNIT:
            raw[i] = _logit(_inside(v))
    return raw


class PackedParameters(nn.Module):
    """The stored values of several learnable terms that map alike, one row per term.

    The `packed` layout trades per-parameter names for speed: one autograd leaf per group of
    terms instead of one per scalar (see docs/compiler.md). `terms` lists (variable, term).
    """

    def __init__(self, rows: list[list[float]], terms: list[tuple[str, str]], dtype: torch.dtype):
        super().__init__()
        self.terms = terms
        self.weight = nn.Parameter(torch.tensor(rows, dtype=dtype))


class TermParameters(nn.Module):
    """One term's stored parameters: `nn.Parameter`s when it learns, buffers when fixed."""

    def __init__(
        self,
        spec: TermSpec,
        values: Sequence[float],
        height: float,
        dtype: torch.dtype,
        packed: tuple[PackedParameters, int] | None = None,
    ):
        super().__init__()
        self.spec = spec
        self.keys_ = [safe_key(n) for n in spec.names]
        # With the packed layout the stored values are row `packed[1]` of one shared parameter
        # (kept in a list so that nn.Module does not register it a second time here).
        self._packed = [packed] if packed is not None else []
        raw = unconstrained(spec, values)
        for key, value, role in zip(self.keys_, raw, spec.roles, strict=True):
            if packed is not None:
                break
            tensor = torch.tensor(value, dtype=dtype)
            if spec.learnable and role != "fixed":
                self.register_parameter(key, nn.Parameter(tensor))
            else:
                self.register_buffer(key, tensor)
        self._values: tuple[Any, list[Tensor]] | None = None
        self.register_buffer("height", torch.tensor(height, dtype=dtype), persistent=False)
        self.register_buffer("lower", torch.tensor(spec.lower, dtype=dtype), persistent=False)
        self.register_buffer("upper", torch.tensor(spec.upper, dtype=dtype), persistent=False)
        if spec.learnable:
            # What the file says, and what was stored for it (see `exact_until_moved`).
            self.register_buffer("initial", torch.tensor(raw, dtype=dtype), persistent=False)
            self.register_buffer("written", torch.tensor(values, dtype=dtype), persistent=False)

    def parameters_in_order(self) -> list[Tensor]:
        """The stored tensors (parameters and buffers) in kind order."""
        if self._packed:
            return list(self.raw().unbind())
        # Straight from the module's dicts: nn.Module.__getattr__ is slow for hundreds of terms.
        params, buffers = self._parameters, self._buffers
        return [params[k] if k in params else buffers[k] for k in self.keys_]  # type: ignore[misc]

    def raw(self) -> Tensor:
        if self._packed:
            holder, row = self._packed[0]
            return holder.weight[row]
        if not self.keys_:
            return self.height.new_zeros(0)
        return torch.stack(self.parameters_in_order())

    def constrained(self) -> Tensor:
        """The parameter values the membership function sees, in kind order."""
        raw = self.raw()
        mapped = map_parameters(self.spec, raw[None], self.lower[None], self.upper[None])[0]
        if not self.spec.learnable:
            return mapped
        return exact_until_moved(mapped, raw == self.initial, self.written, every=True)

    def values(self) -> list[Tensor]:
        """`constrained()` as one 0-d tensor per parameter, as exact mode consumes them.

        A fixed term's values only change when its buffers change in place (load_state_dict)
        or move (.to()): cached on their version counters, device and dtype.
        """
        if self.spec.learnable:
            return list(self.constrained().unbind())
        stored = self.parameters_in_order()
        if not stored:
            return []
        key = (tuple(t._version for t in stored), stored[0].device, stored[0].dtype)
        if self._values is None or self._values[0] != key:
            self._values = (key, list(torch.stack(stored).unbind()))
        return self._values[1]


def exact_until_moved(
    mapped: Tensor, unmoved: Tensor, written: Tensor, every: bool = False
) -> Tensor:
    """`written` (the file's values) where the stored values have not moved, with `mapped`'s
    gradient; `mapped` elsewhere. `every`: one term, whose values all depend on all its stored
    values (a chain of knots), so it reads `written` only while none has moved.

    The mapping's round trip (log, softmax, cumsum) is a few ulps off the file's numbers: enough
    to change a float32 rule controller's trajectory, or the text an untrained system exports.
    `written` is ordered, positive and inside the bounds wherever the mapping is, so every
    guarantee of the mapping holds in both branches.
    """
    if every:
        unmoved = unmoved.all()
    # mapped - mapped.detach() is exactly 0 (a finite mapped) and carries mapped's gradient.
    straight = written + (mapped - mapped.detach())
    return torch.where(unmoved & torch.isfinite(written), straight, mapped)


def map_parameters(spec: TermSpec, raw: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
    """Stored (n, k) values of n terms that share `spec`'s mapping -> constrained (n, k) values.

    `lower`/`upper` are (n,) bounds. Vectorised so smooth mode maps all terms of a kind at once.
    """
    if not spec.learnable:
        return raw
    columns: list[Tensor | None] = [None] * len(spec.names)
    bounded = is_bounded(spec)
    lo, span = lower[:, None], (upper - lower)[:, None]
    if spec.chain:
        knots = raw[:, list(spec.chain)]
        tied = [spec.roles[i] == TIED for i in spec.chain]
        if bounded:
            logits = torch.cat([knots, knots.new_zeros(knots.shape[0], 1)], dim=1)
            if any(tied):
                # exp(-inf) = 0: the tied gaps are exactly zero, and softmax's gradient there
                # is 0 times a finite number (never a NaN).
                closed = torch.tensor([*tied, False], device=raw.device)
                logits = logits.masked_fill(closed, -math.inf)
            fractions = torch.cumsum(torch.softmax(logits, dim=1), dim=1)[:, :-1]
            positions = lo + span * fractions
        else:
            offsets = F.softplus(knots[:, 1:])
            if any(tied[1:]):
                offsets = offsets.masked_fill(torch.tensor(tied[1:], device=raw.device), 0.0)
            offsets = torch.cumsum(offsets, dim=1)
            positions = torch.cat([knots[:, :1], knots[:, :1] + offsets], dim=1)
        for j, i in enumerate(spec.chain):
            columns[i] = positions[:, j]
    for i, role in enumerate(spec.roles):
        if columns[i] is not None:
            continue
        r = raw[:, i]
        if role == POSITIVE:
            columns[i] = F.softplus(r)
        elif role == LOCATION and bounded:
            columns[i] = lower + (upper - lower) * torch.sigmoid(r)
        elif role == UNIT:
            columns[i] = torch.sigmoid(r)
        else:
            columns[i] = r
    return torch.stack(columns, dim=1)  # type: ignore[arg-type]


class RuleWeights(nn.Module):
    """Rule weights in system order.

    Named layout: one submodule per rule, so names read `rules.<block>.<index>.weight`. Packed
    layout: per block one parameter `rules.<block>.learned` holding the weights that learn and
    one buffer `rules.<block>.fixed` holding the others (10,000 rules are two tensors, not
    10,000 modules); `slots_by_name()` maps the per-rule names to them.
    """

    def __init__(self, system: ir.FuzzySystem, dtype: torch.dtype, packed: bool = False) -> None:
        super().__init__()
        self.packed = packed
        self.paths: list[tuple[str, str]] = []
        # packed: (block key, "learned" | "fixed", position in that tensor) per rule
        self.slots: list[tuple[str, str, int]] = []
        learn, lower, upper, initial = [], [], [], []
        for b, block in enumerate(system.rule_blocks):
            block_key = safe_key(block.name or str(b))
            if packed:
                while block_key in self._modules:  # two blocks of one name keep their own weights
                    block_key += "_"
            if block_key not in self._modules:
                self.add_module(block_key, Namespace())
            holder = self._modules[block_key]
            assert holder is not None
            stored: dict[str, list[float]] = {"learned": [], "fixed": []}
            for r, rule in enumerate(block.rules):
                setting = system.weight_learn(rule)
                # Undeclared: [0, 1] with slack above, so a weight of 1 starts exactly at 1.
                lo, hi = setting.bounds or (0.0, 1.0 + _SLACK)
                lo, hi = min(lo, rule.weight), max(hi, rule.weight)
                learns = setting.enabled and hi > lo
                value = _logit(_inside((rule.weight - lo) / (hi - lo))) if learns else rule.weight
                initial.append(value)
                if packed:
                    part = "learned" if learns else "fixed"
                    self.slots.append((block_key, part, len(stored[part])))
                    stored[part].append(value)
                else:
                    cell = Namespace()
                    tensor = torch.tensor(value, dtype=dtype)
                    if learns:
                        cell.register_parameter("weight", nn.Parameter(tensor))
                    else:
                        cell.register_buffer("weight", tensor)
                    holder.add_module(str(r), cell)
                self.paths.append((block_key, str(r)))
                learn.append(learns)
                lower.append(lo)
                upper.append(hi)
            if stored["learned"]:
                holder.register_parameter(
                    "learned", nn.Parameter(torch.tensor(stored["learned"], dtype=dtype))
                )
            if stored["fixed"]:
                holder.register_buffer("fixed", torch.tensor(stored["fixed"], dtype=dtype))
        self.register_buffer("learn", torch.tensor(learn, dtype=torch.bool), persistent=False)
        self.any_learn = any(learn)
        # The file's weights and what was stored for them (see `exact_until_moved`).
        written = [rule.weight for block in system.rule_blocks for rule in block.rules]
        self.register_buffer("initial", torch.tensor(initial, dtype=dtype), persistent=False)
        self.register_buffer("written", torch.tensor(written, dtype=dtype), persistent=False)
        self._cache: tuple[Any, Tensor | None] | None = None
        self.register_buffer("lower", torch.tensor(lower, dtype=dtype), persistent=False)
        self.register_buffer("upper", torch.tensor(upper, dtype=dtype), persistent=False)
        if packed:
            # The stored tensors in a fixed order, and where each rule's weight sits in their
            # concatenation: one cat (and one gather when blocks mix learned and fixed weights).
            self.pieces = [
                (key, part)
                for key in dict.fromkeys(k for k, _, _ in self.slots)
                for part in ("learned", "fixed")
                if part in self._modules[key]._parameters  # type: ignore[union-attr]
                or part in self._modules[key]._buffers  # type: ignore[union-attr]
            ]
            offsets, total = {}, 0
            for key, part in self.pieces:
                offsets[(key, part)] = total
                total += len(self._piece(key, part))
            order = [offsets[(k, part)] + i for k, part, i in self.slots]
            self.in_order = order == list(range(len(order)))
            self.register_buffer("order", torch.tensor(order, dtype=torch.long), persistent=False)

    def _piece(self, key: str, part: str) -> Tensor:
        holder = self._modules[key]
        assert holder is not None
        found = holder._parameters.get(part)
        return found if found is not None else holder._buffers[part]  # type: ignore[return-value]

    def _stored(self) -> list[Tensor]:
        """The stored tensors (their version counters tell when weights change)."""
        if self.packed:
            return [self._piece(key, part) for key, part in self.pieces]
        # The modules' own dicts, not attribute access: this runs on every forward pass.
        cells = [self._modules[b]._modules[r] for b, r in self.paths]  # type: ignore[union-attr]
        return [
            c._parameters["weight"] if "weight" in c._parameters else c._buffers["weight"]  # type: ignore[union-attr,misc]
            for c in cells
        ]

    def raw(self) -> Tensor:
        """The stored (unconstrained) weights in system order."""
        stored = self._stored()
        if not self.packed:
            return torch.stack(stored)
        joined = torch.cat(stored) if len(stored) > 1 else stored[0]
        return joined if self.in_order else joined.index_select(0, self.order)

    def slots_by_name(self) -> dict[str, tuple[Tensor, tuple[int, ...]]]:
        """`<block>.<index>.weight` -> (the stored tensor that holds it, its index there)."""
        if not self.packed:
            return {
                f"{b}.{r}.weight": (t, ())
                for (b, r), t in zip(self.paths, self._stored(), strict=True)
            }
        return {
            f"{b}.{r}.weight": (self._piece(key, part), (i,))
            for (b, r), (key, part, i) in zip(self.paths, self.slots, strict=True)
        }

    def forward(self) -> Tensor:
        if not self.paths:
            return self.lower
        raw = self.raw()
        if not self.any_learn:
            return raw
        mapped = self.lower + (self.upper - self.lower) * torch.sigmoid(raw)
        mapped = exact_until_moved(mapped, raw == self.initial, self.written)
        return torch.where(self.learn, mapped, raw)

    def log_weights(self) -> Tensor | None:
        """log of the weights (smooth mode adds them to log firing strengths); None when every
        weight is fixed at 1, so that nothing needs adding.

        When no weight learns the result is cached until a weight changes in place (e.g. by
        load_state_dict), which tensor version counters tell.
        """
        if self.any_learn or not self.paths:
            weights = self()
            return torch.where(weights > 0, torch.log(weights.clamp_min(1e-300)), -1e30)
        stored = self._stored()
        key = (tuple(w._version for w in stored), stored[0].device, stored[0].dtype)
        if self._cache is None or self._cache[0] != key:
            weights = self.raw()
            logs = torch.where(weights > 0, torch.log(weights.clamp_min(1e-300)), -1e30)
            self._cache = (key, None if bool((weights == 1).all()) else logs)
        return self._cache[1]
