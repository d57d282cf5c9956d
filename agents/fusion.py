"""Fusing a learned actor with compiled fuzzy rules, as the distribution of the executed action.

A `.fz` file's rule blocks play roles for an agent (docs/language.md). This module turns them into
one differentiable layer, `FuzzyLayer`, that a learner (PPO, SAC) calls once per batch:

    layer = FuzzyLayer.build(system, "fuzzc/DynamicNav-v0", env.action_space)
    advice = layer.advise(features)                       # one fuzzy forward for the batch
    dist = layer.fuse_gaussian(mean, log_std, advice)    # or fuse_logits(logits, advice)
    sample = dist.sample()                                # the actor's own sample, and
    log_prob = dist.log_prob(sample)                      # its log-probability (for PPO's ratio)
    executed, shield = layer.shield(sample, advice)       # what the environment receives

The order is fixed: advisory fusion, then gating, then sampling, then supervisory overrides, then
the `safety` section. The first two define the distribution the actor samples from, so gradients
reach both the actor's parameters (theta) and the fuzzy parameters (psi) through its log-prob or
its reparameterised sample. The last two act after sampling and are treated as part of the
environment: the learner stores the actor's own sample and log-prob, and `shield` reports the
executed action and every intervention (which rule block or constraint, on which action, by how
much), which `fuzzc explain` and the intervention penalty read. Where the mean is changed after
sampling, PPO's ratio would be computed for an action the policy never proposed; storing the
pre-shield sample keeps it right.

Advisory fusion (the fuzzy output F, the actor's mean mu, weight lambda):
- additive: mean `mu + lambda * F`;
- multiplicative: mean `mu * (1 + lambda * F)`, and the spread scaled by `|1 + lambda * F|`;
- mixture: `alpha = sigmoid(G(phi))`, a learned gate on the features, mean
  `alpha * mu + (1 - alpha) * F`; G starts at `mixture_prior` (alpha = 0.05 everywhere), so step
  0 is 95% the rules (a gate that started at exactly 0 would pass the actor no gradient);
- selector: a learned per-state choice between the actor's action and the rules' action (a
  two-component mixture; see `SelectorDistribution`).
Dimensions no advisory output drives keep the actor's own mean. Discrete actions: a rounded output
such as cart-pole's `push` (action k where F rounds to k) biases the logits by
`-sharpness * (F - k)^2`, so with zero actor logits the most likely action is the rules' action.

Gating: a `role gating` block's outputs are a safe action; its gate on an action dimension is the
largest firing degree of the block's rules that conclude on it, and the mean moves that far
towards the safe action. Supervisory: where a `role supervisory` block's rules concluding on an
action fire at or above `supervisory_threshold` (0.5: "more true than false"), its output replaces
the sampled action. Safety: every constraint of the `safety` section clips the executed action;
conditions are evaluated on the sets as declared (never on learned ones), so learning cannot move
a hard limit.

What learns: only what the file marks `learn`, with one exception. Outputs that a gating or
supervisory block concludes on keep their consequents as written, and so do those blocks' rule
weights: the safe actions of the expert are not tuned by reward (their firing still follows the
shared, possibly learned input sets, exactly as the exported file will read).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Categorical, Distribution, Independent, Normal, constraints

from fuzzc import ir
from fuzzc.agents.controller import Binding, bind, with_conditions
from fuzzc.agents.networks import GumbelCategorical
from fuzzc.errors import FuzzcError

ADVISORY_FUSIONS = ("additive", "multiplicative", "mixture", "selector")
WEIGHT_SCHEDULES = ("fixed", "linear", "learned")
SELECTOR_ESTIMATORS = ("gumbel", "reinforce")
ROLE_ORDER = ("advisory", "gating", "supervisory")


@dataclass(frozen=True)
class FusionConfig:
    """How the rules and the actor are fused; every field has the default `fuzzc train` uses."""

    fusion: str | None = None  # advisory fusion; None: the file's (`role advisory additive`)
    weight: float = 1.0  # lambda at the start of training
    weight_schedule: str = "fixed"  # fixed | linear (to weight_final) | learned (softplus)
    weight_final: float = 0.0  # lambda at the end of a linear schedule
    sharpness: float = 4.0  # discrete actions: logit bias -sharpness * (F - k)^2
    selector_estimator: str = "gumbel"  # gumbel (pathwise, default) | reinforce (score function)
    selector_temperature: float = 1.0  # Gumbel-softmax temperature
    mixture_prior: float = 0.05  # the mixture gate alpha (the actor's share) at step 0
    selector_prior: float = 0.95  # probability of the rules' action at step 0
    fuzzy_std: float = 0.05  # spread of the rules' component in the selector mixture
    supervisory_threshold: float = 0.5  # firing degree from which a supervisory rule overrides
    mode: str = "exact"  # how the rules are compiled: exact (fuzzylite's semantics) or smooth

    def __post_init__(self) -> None:
        if self.fusion is not None and self.fusion not in ADVISORY_FUSIONS:
            raise FuzzcError(
                f"unknown --fusion {self.fusion!r}", hint=f"use {', '.join(ADVISORY_FUSIONS)}"
            )
        if self.weight_schedule not in WEIGHT_SCHEDULES:
            raise FuzzcError(
                f"unknown weight schedule {self.weight_schedule!r}",
                hint=f"use {', '.join(WEIGHT_SCHEDULES)}",
            )
        if self.selector_estimator not in SELECTOR_ESTIMATORS:
            raise FuzzcError(
                f"unknown selector estimator {self.selector_estimator!r}",
                hint=f"use {', '.join(SELECTOR_ESTIMATORS)}",
            )
        for name in ("selector_prior", "mixture_prior"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise FuzzcError(f"{name} must lie strictly between 0 and 1")
        if self.weight_schedule == "learned" and not self.weight > 0:
            raise FuzzcError("a learned fusion weight must start above 0")


# ------------------------------------------------------------------------- roles as outputs


@dataclass(frozen=True)
class RoleOutput:
    """One column of the layer's fuzzy module: an output as one role's blocks conclude it."""

    role: str
    output: str  # the variable's name in the file
    column: int  # column in the module's output
    action: int  # the action dimension it drives
    rules: tuple[int, ...]  # indices (system order) of the rules that conclude on it


def _copy_name(output: str, role: str) -> str:
    # Not a valid .fz identifier, so it cannot clash with a variable of the file.
    return f"{output}@{role}"


def role_system(system: ir.FuzzySystem) -> tuple[ir.FuzzySystem, list[tuple[str, str]]]:
    """The system with each output copied once per role that concludes on it.

    Each block's conclusions are renamed to its role's copy, so one forward pass gives every
    role's own value of every output, while the input sets (and so the firing of every rule)
    stay shared. Returns the new system and, per new output, (role, original output name).
    Blocks without a role are advisory. Copies of outputs that a gating or supervisory block
    concludes on, and the rule weights of those blocks, are fixed (see the module docstring).
    """
    used: dict[tuple[str, str], None] = {}
    for block in system.rule_blocks:
        role = block.role or "advisory"
        for rule in block.rules:
            for conclusion in rule.consequents:
                used[(role, conclusion.variable)] = None
    guarded = {name for role, name in used if role != "advisory"}
    fixed = ir.Learn(enabled=False)
    copies: list[ir.OutputVariable] = []
    layout: list[tuple[str, str]] = []
    for role in ROLE_ORDER:
        for variable in system.outputs:
            if (role, variable.name) not in used:
                continue
            copy = replace(variable, name=_copy_name(variable.name, role))
            if variable.name in guarded:
                copy = replace(
                    copy,
                    learn=fixed,
                    terms=tuple(replace(t, learn=fixed) for t in variable.terms),
                )
            copies.append(copy)
            layout.append((role, variable.name))
    blocks = []
    for block in system.rule_blocks:
        role = block.role or "advisory"
        rules = []
        for rule in block.rules:
            consequents = tuple(
                replace(c, variable=_copy_name(c.variable, role)) for c in rule.consequents
            )
            rule = replace(rule, consequents=consequents)
            if role != "advisory":
                rule = replace(rule, learn_weight=fixed)
            rules.append(rule)
        blocks.append(replace(block, rules=tuple(rules)))
    return replace(system, outputs=tuple(copies), rule_blocks=tuple(blocks)), layout


@dataclass(frozen=True)
class Constraint:
    """One safety constraint as a clip of action dimension `action` into [lo, hi]."""

    label: str  # its name, or `safety N` (1-based, in file order)
    action: int
    lo: float
    hi: float
    condition: int | None  # column of its condition's degree in the shield module; None: always


@dataclass(frozen=True)
class LogitPlan:
    """Discrete logits biased by one advisory output (see `FuzzyLayer.logit_rows`)."""

    column: int  # the output's column in `FuzzyLayer.outputs`
    width: int  # columns of `FuzzyLayer.outputs` (its context width)
    indices: list[float]  # the actions k
    scale: float  # -sharpness, in float32


def _float32(values: list[float]) -> list[float]:
    # Each value rounded to float32 (to nearest, overflow to inf), as a float32 tensor holds it.
    return array("f", values).tolist()


# --------------------------------------------------------------------------------- the advice


@dataclass
class Advice:
    """What the rules say for a batch of states; every tensor is (N, action dimensions)."""

    advisory: Tensor  # the advisory outputs F (0 where no advisory output drives the dimension)
    advised: Tensor  # bool: an advisory output drives the dimension
    gate: Tensor  # gating degree in [0, 1] (0 where no gating block concludes)
    safe: Tensor  # the gating blocks' safe action
    override: Tensor  # bool: a supervisory rule fires at or above the threshold
    supervisory: Tensor  # the supervisory blocks' action
    conditions: Tensor  # (N, conditional constraints): their conditions' degrees
    alpha: Tensor | None = None  # mixture gate, or the selector's probability of the actor
    features: Tensor | None = None
    outputs: Tensor | None = None  # FuzzyLayer.outputs' role and degree columns, it came from


@dataclass
class Shield:
    """The executed actions of a batch and what the supervisory and safety layers did."""

    executed: Tensor
    overridden: Tensor  # (N, A) bool: a supervisory block replaced the sample
    clipped: Tensor  # (N, A) bool: a safety constraint changed the action
    interventions: list[dict[str, Any]] = field(default_factory=list)

    @property
    def intervened(self) -> Tensor:
        """(N,) bool: the row's executed action differs from the actor's sample."""
        return (self.overridden | self.clipped).any(dim=1)


# ------------------------------------------------------------------------- the fuzzy layer


class FuzzyLayer(nn.Module):
    """A compiled rule file bound to an environment's features and actions, with its roles."""

    def __init__(
        self,
        system: ir.FuzzySystem,
        binding: Binding,
        action_space: Any,
        config: FusionConfig | None = None,
    ) -> None:
        from fuzzc.compiler.compile import compile_system

        super().__init__()
        self.config = config = config or FusionConfig()
        self.system = system
        self.binding = binding
        self.discrete = hasattr(action_space, "n")
        if self.discrete:
            self.action_dim = 1
            self.n_actions = int(action_space.n)
            self.action_start = int(getattr(action_space, "start", 0))
            low = torch.tensor([0.0])
            high = torch.tensor([float(self.n_actions - 1)])
        else:
            if len(action_space.shape) != 1:
                raise FuzzcError(
                    f"fusion needs a flat Box action space, not shape {action_space.shape}"
                )
            self.action_dim = int(action_space.shape[0])
            self.n_actions = 0
            self.action_start = 0
            low = torch.as_tensor(action_space.low, dtype=torch.float32)
            high = torch.as_tensor(action_space.high, dtype=torch.float32)
        self.register_buffer("low", low, persistent=False)
        self.register_buffer("high", high, persistent=False)
        indices = torch.arange(max(self.n_actions, 1), dtype=torch.float32)
        self.register_buffer("indices", indices, persistent=False)

        fusions = {b.fusion for b in system.rule_blocks if (b.role or "advisory") == "advisory"}
        declared = next((f for f in fusions if f), "additive")
        self.fusion = config.fusion or declared
        if config.fusion is None and len(fusions - {None}) > 1:
            raise FuzzcError(
                f"the advisory blocks of {system.name!r} declare different fusions "
                f"({', '.join(sorted(f for f in fusions if f))})",
                system.span,
                hint="declare one, or choose with --fusion",
            )
        if self.discrete and self.fusion == "multiplicative":
            raise FuzzcError(
                "multiplicative fusion needs continuous actions",
                hint="use additive, mixture or selector for a Discrete action space",
            )

        expanded, layout = role_system(system)
        self.module = compile_system(expanded, mode=config.mode)
        rules_of = _rules_concluding(expanded)
        index = {v.name: i for i, v in enumerate(system.outputs)}
        self.columns: list[RoleOutput] = []
        for column, (role, name) in enumerate(layout):
            action = binding.actions[index[name]]
            if action is None:
                continue  # an output that drives no action advises nothing here
            rules = tuple(rules_of.get(_copy_name(name, role), ()))
            self.columns.append(RoleOutput(role, name, column, action, rules))
        self._role_outputs = len(layout)  # the module's outputs (some may drive no action)
        self._role_columns = {
            role: [c for c in self.columns if c.role == role] for role in ROLE_ORDER
        }
        self.has_gating = bool(self._role_columns["gating"])
        self.needs_trace = self.has_gating or bool(self._role_columns["supervisory"])
        # Columns of the degree of every gating or supervisory output (after the role columns).
        self._degree_columns = [c for c in self.columns if c.role != "advisory" and c.rules]

        # Safety conditions on the declared sets, in a module that never learns (compiled with
        # nothing learnable, so not even the small gap a learnable set's knots start with).
        bare = _frozen(replace(system, rule_blocks=()))
        self.constraints = _constraints(system, binding)
        shield = compile_system(with_conditions(bare), mode="exact")
        for parameter in shield.parameters():
            parameter.requires_grad_(False)
        self._shield = [shield]  # a list: not a submodule, so never in parameters()/state_dict()
        self._n_outputs = len(system.outputs)
        self._conditional = any(c.condition is not None for c in self.constraints)
        self._safety_steps = self._fold_safety()
        self._gathers = self._gather_indices()
        self._zero = torch.zeros(())
        self._guarding = bool(self._role_columns["gating"] or self._role_columns["supervisory"])
        self._idle_rows: dict[int, tuple[Tensor, Tensor, Tensor]] = {}
        # Discrete actions that no supervisory block replaces and whose safety section only
        # clips unconditionally to limits that hold every action: the shield never acts.
        self.shield_never_acts = (
            self.discrete
            and not self._role_columns["supervisory"]
            and all(
                not isinstance(step, Constraint)
                and float(step[0][0]) <= 0
                and float(step[1][0]) >= self.n_actions - 1
                for step in self._safety_steps
            )
        )

        n_features = len(system.inputs)
        if self.fusion == "mixture":
            self.gate = nn.Linear(n_features, self.action_dim)
            nn.init.zeros_(self.gate.weight)
            prior = config.mixture_prior
            nn.init.constant_(self.gate.bias, math.log(prior) - math.log1p(-prior))
        if self.fusion == "selector":
            self.selector = nn.Linear(n_features, 1)
            nn.init.zeros_(self.selector.weight)
            prior = config.selector_prior
            nn.init.constant_(self.selector.bias, math.log(1 - prior) - math.log(prior))
        if config.weight_schedule == "learned":
            start = config.weight
            self.raw_weight = nn.Parameter(torch.tensor(start + math.log(-math.expm1(-start))))
        self.progress = 0.0  # share of training done, for a linear weight schedule
        # What may learn, decided once: a trainer may hold these still for a while (critic
        # warm-up) by switching requires_grad off and on again.
        self._learnable = [p for p in self.parameters() if p.requires_grad]
        self._module_learns = [p for p in self.module.parameters() if p.requires_grad]
        self._plan_from = (expanded, with_conditions(bare))
        fast = RolloutOutputs.build(self, expanded, self._plan_from[1], config.mode)
        self._fast = [fast] if fast is not None else []  # a list, as the shield module
        self.logit_plan = self._plan_logits()

    @classmethod
    def build(
        cls,
        system: ir.FuzzySystem,
        env_id: str,
        action_space: Any,
        config: FusionConfig | None = None,
        observation_space: Any = None,
    ) -> FuzzyLayer:
        binding = bind(system, env_id, observation_space, action_space)
        return cls(system, binding, action_space, config)

    def _plan_logits(self) -> LogitPlan | None:
        """Where advisory additive rules bias Discrete logits and nothing else acts (no gating
        or supervisory block, a shield that never acts, a weight that does not learn): the
        rollout's fused logits from the rules' floats in one addition (`logit_rows`)."""
        if not self.discrete or self.fusion != "additive" or self._guarding:
            return None
        if self.config.weight_schedule == "learned" or not self.shield_never_acts:
            return None
        value, driven, _, _ = self._gathers["advisory"]
        if not bool(driven[0]):
            return None
        return LogitPlan(
            column=int(value[0]),
            width=self.context_width,
            indices=[float(k) for k in range(self.n_actions)],
            scale=_float32([-self.config.sharpness])[0],
        )

    def logit_bias(self, outputs: Tensor) -> Tensor:
        """`logit_plan`'s bias columns -sharpness * (F - k)^2 of a batch of the rules' outputs
        (`outputs`' layout), 0 where F is NaN (no advice: the actor's logits plus 0)."""
        plan = self.logit_plan
        assert plan is not None
        value = outputs[:, plan.column : plan.column + 1]
        bias = plan.scale * (value - self.indices) ** 2
        return torch.where(value == value, bias, self._zero)

    def logit_rows(self, x: Tensor) -> tuple[Tensor, Tensor] | None:
        """For a rollout's few rows (`logit_plan`): the shift lambda * bias the actor's logits
        take, (N, actions), and the context a learner stores, (N, width + actions): the rules'
        outputs as `outputs(x)` gives them, then the bias as `logit_bias` makes it. Computed
        on the one-row plan's floats, each operation rounded to float32 as the tensors round
        it (float64 arithmetic rounded once to float32 is the float32 result of +, - and *);
        None where the one-row plan does not take the rows."""
        plan = self.logit_plan
        if plan is None or not self._fast or self.learning():
            return None
        y = self._fast[0].floats(x)
        if y is None:
            return None
        width, indices, scale = plan.width, plan.indices, plan.scale
        n, rows = len(indices), len(y)
        if width == 1:
            values = advice = _float32([row[0] for row in y])
        else:
            values = _float32([v for row in y for v in row[:width]])
            advice = values[plan.column :: width]
        squares = _float32([e * e for e in _float32([v - k for v in advice for k in indices])])
        bias = _float32([scale * e for e in squares])
        if any(v != v for v in advice):  # no advice: the actor's logits (plus 0)
            bias = [0.0 if advice[i // n] != advice[i // n] else b for i, b in enumerate(bias)]
        lam = self._lambda()
        assert isinstance(lam, float)
        # The shift (rounded by float32 below), then each row's outputs and bias: one array.
        flat = bias[:] if lam == 1.0 else [lam * b for b in bias]
        for i in range(rows):
            flat += values[i * width : (i + 1) * width]
            flat += bias[i * n : (i + 1) * n]
        block = np.array(flat, dtype=np.float32)
        cut = rows * n
        return (
            torch.from_numpy(block[:cut].reshape(rows, n)),
            torch.from_numpy(block[cut:].reshape(rows, width + n)),
        )

    # ---------------------------------------------------------------------- parameters
    def fuzzy_parameters(self) -> list[nn.Parameter]:
        """psi: the rule file's learnable parameters and the fusion's own (gate, weight)."""
        return list(self._learnable)

    def weight(self) -> Tensor:
        """lambda now (a tensor, learnable under the `learned` schedule)."""
        config = self.config
        if config.weight_schedule == "learned":
            return nn.functional.softplus(self.raw_weight)
        value = config.weight
        if config.weight_schedule == "linear":
            t = min(max(self.progress, 0.0), 1.0)
            value = config.weight + t * (config.weight_final - config.weight)
        return torch.tensor(value, dtype=torch.float32, device=self.low.device)

    def _lambda(self) -> Tensor | float:
        """lambda for the fusion arithmetic: a Python float unless it learns (a float32 tensor
        times a number is the same product, without a tensor built on every step)."""
        config = self.config
        if config.weight_schedule == "learned":
            return nn.functional.softplus(self.raw_weight)
        # Rounded once per progress value (np.float32 costs more than the fusion's arithmetic).
        progress = self.progress
        kept = self.__dict__.get("_lambda_kept")
        if kept is not None and kept[0] == progress:
            return kept[1]
        value = float(np.float32(config.weight))
        if config.weight_schedule == "linear":
            t = min(max(progress, 0.0), 1.0)
            value = float(np.float32(config.weight + t * (config.weight_final - config.weight)))
        self.__dict__["_lambda_kept"] = (progress, value)
        return value

    def set_progress(self, fraction: float) -> None:
        self.progress = float(fraction)

    # ---------------------------------------------------------------------- the advice
    def _gather_indices(self) -> dict[str, tuple[Tensor, Tensor, Tensor, Tensor]]:
        """Per role: for each action dimension, the output column that drives it (the last, as
        assignments in file order would leave it), whether one does, its degree column, and
        whether it has one; columns index `outputs`' layout (role columns, then degrees)."""
        degree_of = {id(c): self._role_outputs + i for i, c in enumerate(self._degree_columns)}
        found = {}
        for role in ROLE_ORDER:
            value = [0] * self.action_dim
            degree = [0] * self.action_dim
            driven = [False] * self.action_dim
            graded = [False] * self.action_dim
            for c in self._role_columns[role]:
                value[c.action] = c.column
                driven[c.action] = True
                graded[c.action] = id(c) in degree_of
                degree[c.action] = degree_of.get(id(c), 0)
            found[role] = (
                torch.tensor(value),
                torch.tensor(driven),
                torch.tensor(degree),
                torch.tensor(graded),
            )
        # The three roles side by side, for `advise`'s one gather (degrees: gating, supervisory).
        found["all"] = (
            torch.cat([found[role][0] for role in ROLE_ORDER]),
            torch.cat([found[role][1] for role in ROLE_ORDER]),
            torch.cat([found[role][2] for role in ROLE_ORDER[1:]]),
            torch.cat([found[role][3] for role in ROLE_ORDER[1:]]),
        )
        return found

    def freeze(self) -> None:
        """Keep every parameter as it is for good (no `learn` mark counts any more: the
        no-MF-learning ablation). The rules' graph-free plan is then built as for a file with
        nothing marked, so the safety conditions join its one pass."""
        for parameter in self.parameters():
            parameter.requires_grad_(False)
        self._module_learns = []
        expanded, conditions = self._plan_from
        fast = RolloutOutputs.build(self, expanded, conditions, self.config.mode)
        self._fast = [fast] if fast is not None else []

    def learning(self) -> bool:
        """Whether the rules' forward needs a graph now. Rules with nothing to learn are a
        constant of the update: evaluated without autograd, exact mode takes its fast plans."""
        return torch.is_grad_enabled() and self.learns()

    def learns(self) -> bool:
        """Whether an optimiser may move the rules' values now (with or without a graph)."""
        return any(p.requires_grad for p in self._module_learns)

    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> FuzzyLayer:
        self.__dict__.pop("_stamped", None)  # .to() and the like may replace buffers
        return super()._apply(fn, *args, **kwargs)

    def values_stamp(self) -> list[int]:
        """The version counters of everything `advise` reads (the rules, a gate, a selector):
        an optimiser step (the learners move the counters after their fused steps) or a load
        changes the stamp, so advice kept with an earlier stamp is known to be stale."""
        stored = self.__dict__.get("_stamped")
        if stored is None:
            stored = list(self.state_dict(keep_vars=True).values())
            self.__dict__["_stamped"] = stored
        return [t._version for t in stored]

    @property
    def context_width(self) -> int:
        """Columns of `Advice.outputs`: what a learner may store to pass back as `outputs`."""
        return self._role_outputs + len(self._degree_columns)

    def outputs(self, x: Tensor) -> Tensor:
        """The rules' numbers for a batch (N, inputs): each role column's value, then each
        gating or supervisory output's degree (the largest firing degree of its rules), then,
        where `RolloutOutputs` computes them in the same pass, the safety conditions' degrees.

        Without a gradient to build, one no-grad forward of `RolloutOutputs` (the compiler's
        stacked plan or its one-row path; a few rows go one by one); otherwise the module, with
        its trace where degrees are needed.
        """
        x = x.to(torch.float32)
        learning = self.learning()
        fast = self._fast[0] if self._fast else None
        if not learning and fast is not None:
            y = fast.rows(x)
            if y is not None:
                return y
        with torch.set_grad_enabled(learning):
            if not self._degree_columns:
                y = self.module(x) if learning else by_rows(self.module, x)
                return y.to(torch.float32)
            y, trace = self.module(x, trace=True)
        firing = trace.firing.to(torch.float32)
        degrees = [firing[:, list(c.rules)].amax(dim=1) for c in self._degree_columns]
        return torch.cat([y.to(torch.float32), torch.stack(degrees, dim=1)], dim=1)

    def _idle(self, n: int) -> tuple[Tensor, Tensor, Tensor]:
        """For n rows: the fields of roles the file has no block for (zeros, and `override`
        as zeros compare with the threshold), and no conditions; made once per n, never
        written to (every use of an advice's field makes a new tensor)."""
        found = self._idle_rows.get(n)
        if found is None:
            with torch.inference_mode(False):  # usable in an update's graph too
                zeros = torch.zeros((n, self.action_dim))
                override = zeros >= self.config.supervisory_threshold
                found = (zeros, override, torch.zeros((n, 0)))
            self._idle_rows[n] = found
        return found

    def advise(
        self, features: Tensor, outputs: Tensor | None = None, conditions: bool = True
    ) -> Advice:
        """One batched fuzzy forward: every role's value for every action dimension.

        `outputs`: what `outputs(features)` gave for these rows, stored by a learner (valid
        while the rules' values have not changed); `conditions=False` leaves the safety
        conditions out (a learner's update never shields).
        """
        x = features.to(torch.float32)
        y = self.outputs(x) if outputs is None else outputs
        n, a = x.shape[0], self.action_dim
        idle = self._idle(n)
        zero = self._zero
        found = idle[2]
        if conditions and self._conditional:
            start = self.context_width
            if y.shape[1] > start:  # computed in the same pass
                found = y[:, start:]
            else:
                shield = self._shield[0]
                with torch.no_grad():
                    found = by_rows(shield, x.to(shield.dtype))[:, self._n_outputs :]
                found = found.to(torch.float32)
        if not self._guarding:  # advisory blocks only: the other roles' fields say nothing
            value, driven, _, _ = self._gathers["advisory"]
            values = y.index_select(1, value)
            # An output whose rules did not fire takes its default; NaN (no default) says
            # nothing, so that dimension is left to the actor.
            advised = (values == values) & driven
            advisory = torch.where(advised, values, zero)
            safe = supervisory = gate = idle[0]
            override = idle[1]
        else:  # every role at once (advisory, gating, supervisory: A columns each)
            value, driven, degree, graded = self._gathers["all"]
            values = y.index_select(1, value)
            known = (values == values) & driven
            values = torch.where(known, values, zero)
            if self._degree_columns:  # the gating and supervisory blocks' degrees (2A columns)
                degrees = y.index_select(1, degree).clamp(0.0, 1.0)
                degrees = torch.where(known[:, a:] & graded, degrees, zero)
                gate, fire = degrees[:, :a], degrees[:, a:]
                override = fire >= self.config.supervisory_threshold
            else:
                gate, override = idle[0], idle[1]
            advisory, safe, supervisory = values[:, :a], values[:, a : 2 * a], values[:, 2 * a :]
            advised = known[:, :a]
        alpha = None
        if self.fusion == "mixture":
            alpha = torch.sigmoid(self.gate(x))
        elif self.fusion == "selector":
            alpha = torch.sigmoid(self.selector(x))  # probability of the actor's action
        kept = y if y.shape[1] == self.context_width else y[:, : self.context_width]
        return Advice(advisory, advised, gate, safe, override, supervisory, found, alpha, x, kept)

    # ------------------------------------------------------------ fused distributions
    def fused_mean(self, mean: Tensor, advice: Advice) -> tuple[Tensor, Tensor]:
        """(mean, spread factor) after advisory fusion and gating, before sampling."""
        lam = self._lambda()
        f, advised = advice.advisory, advice.advised
        scale = torch.ones_like(mean)
        if self.fusion == "additive":
            mean = torch.where(advised, mean + lam * f, mean)
        elif self.fusion == "multiplicative":
            factor = 1 + lam * f
            mean = torch.where(advised, mean * factor, mean)
            # A factor near 0 would make the policy deterministic (log-prob -> +inf).
            scale = torch.where(advised, factor.abs().clamp_min(1e-3), scale)
        elif self.fusion == "mixture":
            assert advice.alpha is not None
            mixed = advice.alpha * mean + (1 - advice.alpha) * f
            mean = torch.where(advised, mixed, mean)
        if self.has_gating:
            mean = mean + advice.gate * (advice.safe - mean)
        return mean, scale

    def fuse_gaussian(self, mean: Tensor, log_std: Tensor, advice: Advice) -> Distribution:
        """The distribution (over the action vector) the actor samples from."""
        std = log_std.exp().expand_as(mean)
        if self.fusion == "selector":
            return self._selector(mean, std, advice)
        fused, scale = self.fused_mean(mean, advice)
        return Independent(Normal(fused, std * scale), 1)

    def fuse_logits(self, logits: Tensor, advice: Advice) -> Distribution:
        """Discrete actions: the fuzzy output biases the actor's logits (see module docstring)."""
        k = self.indices
        lam = self._lambda()

        def bias(value: Tensor) -> Tensor:
            if value.shape[1] != 1:
                value = value[:, :1]
            return -self.config.sharpness * (value - k) ** 2

        advised = advice.advised
        if advised.shape[1] != 1:
            advised = advised[:, :1]
        if self.fusion == "additive":
            shift = bias(advice.advisory)
            if not isinstance(lam, float) or lam != 1.0:  # times 1.0 is the same number
                shift = lam * shift
            logits = torch.where(advised, logits + shift, logits)
        elif self.fusion in ("mixture", "selector"):
            # Mix probabilities: alpha of the actor's, the rest of the rules' sharp preference.
            assert advice.alpha is not None
            alpha = advice.alpha[:, :1].clamp(1e-6, 1.0)
            actor = torch.log_softmax(logits, dim=-1) + alpha.log()
            rules = torch.log_softmax(lam * bias(advice.advisory), dim=-1) + torch.log1p(-alpha)
            mixed = torch.logsumexp(torch.stack([actor, rules]), dim=0)
            logits = torch.where(advised, mixed, logits)
        if self.has_gating:
            g = advice.gate[:, :1]
            logits = (1 - g) * logits + g * bias(advice.safe)
        return GumbelCategorical(logits)

    def _selector(self, mean: Tensor, std: Tensor, advice: Advice) -> Distribution:
        assert advice.alpha is not None
        fuzzy = torch.where(advice.advised, advice.advisory, mean)
        fuzzy_mean, _ = self.fused_mean(fuzzy, replace(advice, advisory=fuzzy))
        actor_mean = mean + advice.gate * (advice.safe - mean) if self.has_gating else mean
        # Dimensions the rules do not advise keep the actor's spread in both components.
        fuzzy_std = torch.where(advice.advised, torch.full_like(std, self.config.fuzzy_std), std)
        return SelectorDistribution(
            advice.alpha[:, 0],
            actor_mean,
            std,
            fuzzy_mean,
            fuzzy_std,
            temperature=self.config.selector_temperature,
            estimator=self.config.selector_estimator,
        )

    def fuse_sample(
        self, action: Tensor, log_prob: Tensor, advice: Advice, centre: Tensor
    ) -> tuple[Tensor, Tensor]:
        """SAC: the fused action from the actor's reparameterised draw, and its log-density.

        SAC's actor is a squashed Gaussian; fusion transforms its draw (in the action's units)
        and the change of variables corrects the log-density: additive shifts it (Jacobian 1),
        multiplicative scales it by `1 + lambda * F`, mixture by `alpha`, gating by `1 - g`.
        The additive residual is the draw minus the action box's centre, so a zero actor adds
        nothing. The selector's mixture has no such closed form here: SAC refuses it.
        """
        if self.fusion == "selector":
            raise FuzzcError("selector fusion needs PPO", hint="use --algo ppo, or another fusion")
        lam = self._lambda()
        f, advised = advice.advisory, advice.advised
        zero = torch.zeros_like(action)
        if self.fusion == "additive":
            action = torch.where(advised, action - centre + lam * f, action)
        elif self.fusion == "multiplicative":
            factor = 1 + lam * f
            factor = torch.where(factor.abs() < 1e-3, torch.full_like(factor, 1e-3), factor)
            action = torch.where(advised, action * factor, action)
            log_prob = log_prob - torch.where(advised, factor.abs().log(), zero).sum(-1)
        elif self.fusion == "mixture":
            assert advice.alpha is not None
            alpha = advice.alpha.expand_as(action)
            action = torch.where(advised, alpha * action + (1 - alpha) * f, action)
            log_prob = log_prob - torch.where(advised, alpha.log(), zero).sum(-1)
        if self.has_gating:
            keep = (1 - advice.gate).clamp_min(1e-3)
            action = action + advice.gate * (advice.safe - action)
            log_prob = log_prob - keep.log().sum(-1)
        return action, log_prob

    def deterministic(self, dist: Distribution) -> Tensor:
        """The action an evaluation takes: the mean (Gaussian), the mode (logits, selector)."""
        if isinstance(dist, Categorical):
            return dist.probs.argmax(dim=-1, keepdim=True).to(torch.float32)
        if isinstance(dist, SelectorDistribution):
            return dist.mode
        return dist.mean

    # --------------------------------------------------------------------------- shield
    @torch.no_grad()
    def shield(self, action: Tensor, advice: Advice) -> Shield:
        """Supervisory overrides, then the safety section, then the action space's bounds.

        `action` is (N, A) (for Discrete, the index as a float column). Returns the executed
        actions with a record of every intervention.

        Most steps change nothing, so the executed action is first computed in a few batched
        operations (`_safety_steps`: consecutive unconditional clips fold into one); only where
        that differs from the sample does the constraint-by-constraint pass below run again,
        for the record of who changed what. Clips are exact, so both give the same actions.
        """
        a = action.detach().to(torch.float32)
        if self.discrete:
            a = a.reshape(-1, 1)
        executed = a
        if self._role_columns["supervisory"]:
            supervisory = advice.supervisory.round() if self.discrete else advice.supervisory
            executed = torch.where(advice.override, supervisory, executed)
        for step in self._safety_steps:
            if isinstance(step, Constraint):  # conditional: clips the rows where it holds
                column = executed[:, step.action]
                clipped = column.clamp(*self._bounds_of(step))
                holds = advice.conditions[:, step.condition] >= 0.5
                executed = executed.clone()
                executed[:, step.action] = torch.where(holds, clipped, column)
            else:
                executed = torch.clamp(executed, step[0], step[1])
        if self.discrete:
            executed = executed.round()
        if torch.equal(executed, a):
            none = torch.zeros(a.shape, dtype=torch.bool, device=a.device)
            return Shield(executed, none, none, [])
        return self._shield_recorded(action, advice)

    def _bounds_of(self, constraint: Constraint) -> tuple[float, float]:
        if not self.discrete:
            return constraint.lo, constraint.hi
        lo, hi = constraint.lo, constraint.hi  # as _discrete_clip: whole actions inside
        return (math.ceil(lo) if math.isfinite(lo) else lo), (
            math.floor(hi) if math.isfinite(hi) else hi
        )

    def _fold_safety(self) -> list[Constraint | tuple[Tensor, Tensor]]:
        """The safety section and the action space's bounds as a few batched clips: a run of
        unconditional constraints is one clip of every dimension into [L, H], where L and H are
        what the run makes of -inf and +inf (a composition of clips is the clip between those);
        a conditional constraint stays a step of its own."""
        steps: list[Constraint | tuple[Tensor, Tensor]] = []
        lo = [-math.inf] * self.action_dim
        hi = [math.inf] * self.action_dim
        pending = False

        def flush() -> None:
            steps.append((torch.tensor(lo), torch.tensor(hi)))

        limits = [*self.constraints, None]  # None: the action space's bounds, last
        for constraint in limits:
            if constraint is not None and constraint.condition is not None:
                if pending:
                    flush()
                    lo[:] = [-math.inf] * self.action_dim
                    hi[:] = [math.inf] * self.action_dim
                    pending = False
                steps.append(constraint)
                continue
            for dim in range(self.action_dim):
                if constraint is None:
                    low, high = float(self.low[dim]), float(self.high[dim])
                elif constraint.action == dim:
                    low, high = self._bounds_of(constraint)
                else:
                    continue
                # As torch.clamp: max with the floor, then min with the cap.
                lo[dim] = min(max(lo[dim], low), high)
                hi[dim] = min(max(hi[dim], low), high)
            pending = True
        flush()
        return steps

    def _shield_recorded(self, action: Tensor, advice: Advice) -> Shield:
        """The shield constraint by constraint, recording each intervention."""
        a = action.detach().to(torch.float32).clone()
        if self.discrete:
            a = a.reshape(-1, 1)
        proposed = a.clone()
        override = advice.override
        supervisory = advice.supervisory
        if self.discrete:
            supervisory = supervisory.round()
        a = torch.where(override, supervisory, a)
        before_safety = a.clone()
        changed_by: list[tuple[Constraint, Tensor]] = []
        for constraint in self.constraints:
            column = a[:, constraint.action].clone()
            clipped = column.clamp(constraint.lo, constraint.hi)
            if self.discrete:
                clipped = _discrete_clip(column, constraint.lo, constraint.hi)
            if constraint.condition is not None:
                holds = advice.conditions[:, constraint.condition] >= 0.5
                clipped = torch.where(holds, clipped, column)
            a[:, constraint.action] = clipped
            changed_by.append((constraint, clipped != column))
        a = torch.maximum(torch.minimum(a, self.high), self.low)
        if self.discrete:
            a = a.round()
        clipped = a != before_safety
        record = self._interventions(proposed, before_safety, a, override, changed_by)
        return Shield(a, override & (before_safety != proposed), clipped, record)

    def _interventions(
        self,
        proposed: Tensor,
        supervised: Tensor,
        executed: Tensor,
        override: Tensor,
        changed_by: list[tuple[Constraint, Tensor]],
    ) -> list[dict[str, Any]]:
        rows = (override | (executed != proposed)).any(dim=1).nonzero().flatten().tolist()
        if not rows:
            return []
        blocks = [b.name for b in self.system.rule_blocks if b.role == "supervisory"]
        record = []
        for row in rows:
            for dim in range(self.action_dim):
                if bool(override[row, dim]) and supervised[row, dim] != proposed[row, dim]:
                    record.append(
                        {
                            "row": row,
                            "action": dim,
                            "by": "supervisory " + ", ".join(blocks),
                            "change": float(supervised[row, dim] - proposed[row, dim]),
                        }
                    )
                if executed[row, dim] != supervised[row, dim]:
                    labels = [c.label for c, m in changed_by if c.action == dim and bool(m[row])]
                    record.append(
                        {
                            "row": row,
                            "action": dim,
                            "by": ", ".join(labels) or "action space",
                            "change": float(executed[row, dim] - supervised[row, dim]),
                        }
                    )
        return record

    def to_env(self, executed: Tensor) -> Any:
        """Executed actions in the action space's own type (numpy) for `env.step`."""
        if self.discrete:
            return executed[:, 0].to(torch.int64).numpy() + self.action_start
        return executed.numpy()


ROWS_ONE_BY_ONE = 6  # up to this many rows, the one-row path row by row beats the stacked plan


def by_rows(module: nn.Module, x: Tensor) -> Tensor:
    """`module(x)` without a graph; a batch of a few rows goes through the one-row path row by
    row (measured on the shipped rules: 4 rows 190 us against 350 us stacked; from about 8
    rows the stacked plan wins). The one-row path computes in float64 and rounds once, so a
    value may differ from the stacked plan's float32 in the last bit, as it does for one row."""
    n = x.shape[0]
    if 1 < n <= ROWS_ONE_BY_ONE and x.device.type == "cpu":
        return torch.cat([module(x[i : i + 1]) for i in range(n)])
    return module(x)


class RolloutOutputs:
    """`FuzzyLayer.outputs` in one no-grad forward: the role columns, each gating or
    supervisory output's degree, and (rules that never learn) the safety conditions.

    The trace that gives rule firing degrees costs the term-by-term engine (1.2 ms for one
    row of rules/nav.fz against 30 us without). Instead each degree is an extra output of a
    second compiled module: a constant term 1, aggregation maximum, weighted sum, concluded by
    a copy of every rule that concludes the role's output, in a copy of its block (the same
    operators), so its value is max over those rules of weight * antecedent: the trace's
    firing, bit for bit (tests/agents/test_fusion.py). The role columns come first, exactly as
    the layer's own module computes them (the added blocks touch only the added outputs).

    The layer's module stays the one that learns, exports and explains; this one follows its
    values: its state dict holds every key of the layer's module, and when their versions move
    (an optimiser step, load_state_dict) the values are copied over before the next call. The
    safety conditions join only when nothing in the module can learn (then its sets are the
    declared ones, which conditions must read); a load that changes such a module's values
    retires this path (the trace path is always right). NaN inputs take the trace path too
    (a NaN degree is NaN there, 0 here). Exact mode only: smooth mode's maximum is smooth.
    """

    def __init__(self, layer: FuzzyLayer, module: nn.Module) -> None:
        self.layer, self.module = layer, module
        source = layer.module.state_dict(keep_vars=True)
        self.source = [(k, t) for k, t in source.items() if k != "previous_outputs"]
        learns = {id(p) for p in layer._module_learns}
        # Only what may learn is followed; any other change (a load of other rules' values)
        # retires this path, as our degree rules copied those values when built.
        self.follows = {k for k, t in self.source if id(t) in learns}
        self.tensors = [t for _, t in self.source]
        self.n_inputs = len(module.input_names)
        self.retired = False
        self.seen = self._versions()
        # The compiled module's one-row plan for its current values, taken lazily (only a call
        # of a few rows reads it, and values copied over invalidate it; see `rows`).
        self._row: Any = None
        # No output locks its previous value here (`build`), so this state is never read.
        self._previous = module.previous_outputs.tolist()

    @classmethod
    def build(
        cls,
        layer: FuzzyLayer,
        expanded: ir.FuzzySystem,
        conditions: ir.FuzzySystem,
        mode: str,
    ) -> RolloutOutputs | None:
        from fuzzc.compiler.compile import compile_system

        if mode != "exact" or any(v.lock_previous for v in expanded.outputs):
            return None
        rules = list(expanded.rules())
        degree_of: dict[int, list[str]] = {}
        outputs = []
        for c in layer._degree_columns:
            name = f"{_copy_name(c.output, c.role)}@degree"
            outputs.append(
                ir.OutputVariable(
                    name,
                    0.0,
                    1.0,
                    terms=(ir.Term("one", "constant", (1.0,), learn=ir.Learn(enabled=False)),),
                    aggregation="maximum",
                    defuzzifier=ir.Defuzzifier("weighted_sum", ts_type="takagi_sugeno"),
                    default=0.0,
                    learn=ir.Learn(enabled=False),
                )
            )
            for index in c.rules:
                block, rule = rules[index]
                if block.activation.kind != "general" or not rule.enabled:
                    return None  # the trace's degrees are not a maximum of firings there
                degree_of.setdefault(index, []).append(name)
        blocks, index = [], 0
        for block in expanded.rule_blocks:
            copied = []
            for rule in block.rules:
                names = degree_of.get(index, [])
                index += 1
                if names:
                    conclusions = tuple(ir.Proposition(n, "one") for n in names)
                    copied.append(replace(rule, consequents=conclusions, name=None))
            if copied:
                blocks.append(replace(block, name=f"{block.name}@degrees", rules=tuple(copied)))
        extra_outputs: tuple[ir.OutputVariable, ...] = ()
        extra_blocks: tuple[ir.RuleBlock, ...] = ()
        if layer._conditional and not layer._module_learns:
            extra_outputs = conditions.outputs[len(layer.system.outputs) :]
            extra_blocks = conditions.rule_blocks[-1:]
        system = replace(
            expanded,
            outputs=(*expanded.outputs, *outputs, *extra_outputs),
            rule_blocks=(*expanded.rule_blocks, *blocks, *extra_blocks),
        )
        try:
            module = compile_system(system, mode="exact")
        except FuzzcError:
            return None
        for parameter in module.parameters():
            parameter.requires_grad_(False)
        ours, theirs = module.state_dict(), layer.module.state_dict()
        if any(k not in ours or ours[k].shape != t.shape for k, t in theirs.items()):
            return None  # another layout of parameters: values could not follow
        found = cls(layer, module)
        if not found._copy():
            return None
        return found

    def _versions(self) -> list[int]:
        return [t._version for t in self.tensors]

    def _copy(self) -> bool:
        """Take the layer module's values; False where they cannot be followed."""
        ours = self.module.state_dict(keep_vars=True)
        changed = [(k, t) for k, t in self.source if not torch.equal(ours[k], t)]
        if any(k not in self.follows for k, _ in changed):
            return False
        with torch.no_grad():
            for key, value in changed:
                ours[key].copy_(value)
        self.seen = self._versions()
        self._row = None
        return True

    def ready(self, x: Tensor) -> bool:
        if self.retired or x.device.type != "cpu":
            return False
        if self._versions() != self.seen and not self._copy():
            self.retired = True
            return False
        return not bool(torch.isnan(x).any())

    def __call__(self, x: Tensor) -> Tensor:
        with torch.no_grad():
            return by_rows(self.module, x).to(torch.float32)

    def rows(self, x: Tensor) -> Tensor | None:
        """`ready(x)` and `self(x)` in one, for a few rows on the CPU (a rollout's step): the
        module's one-row plan called on each row's floats directly, the values `by_rows` gives
        (the same plan, through the module's forward once per row, which costs more than the
        rules: 4 rows of rules/control.fz 150 against 45 us). None where this path does not
        take the rows (`ready` is False)."""
        y = self.floats(x)
        if y is not None:
            return torch.tensor(y, dtype=torch.float32)
        if self.retired or not x.is_cpu or bool(torch.isnan(x).any()):
            return None  # NaN inputs: the trace path (see the class docstring)
        return self(x)  # more rows, or no one-row plan: the module (it checks the shape)

    def floats(self, x: Tensor) -> list[list[float]] | None:
        """What `rows(x)` gives, before it is a tensor: each row's outputs on the one-row
        plan, in float64 (a float32 tensor of them is `rows(x)`); None where `rows` would not
        take the one-row plan (more rows, NaN inputs, another device, a retired path)."""
        if self.retired or not x.is_cpu or x.dim() != 2:
            return None
        if self._versions() != self.seen and not self._copy():
            self.retired = True
            return None
        values = x.tolist()
        if not 0 < len(values) <= ROWS_ONE_BY_ONE or len(values[0]) != self.n_inputs:
            return None
        row = self._one_row()
        if row is None or _has_nan(values):
            return None
        return row.many(values, checked=True)

    def _one_row(self) -> Any:
        row = self._row
        if row is None:
            stacked = getattr(self.module, "stacked", None) is not None
            row = self._row = (self.module._prepared()[1] if stacked else None) or False
        return row or None


def _has_nan(rows: list[list[float]]) -> bool:
    total = sum(map(sum, rows))  # NaN where a value is (or where infinities cancel)
    return total != total and any(v != v for row in rows for v in row)


def _discrete_clip(index: Tensor, lo: float, hi: float) -> Tensor:
    # The nearest indices inside [lo, hi]: an index constraint keeps whole actions.
    lo = math.ceil(lo) if math.isfinite(lo) else lo
    hi = math.floor(hi) if math.isfinite(hi) else hi
    return index.clamp(lo, hi)


def _frozen(system: ir.FuzzySystem) -> ir.FuzzySystem:
    fixed = ir.Learn(enabled=False)

    def variable(v):  # type: ignore[no-untyped-def]
        return replace(v, learn=fixed, terms=tuple(replace(t, learn=fixed) for t in v.terms))

    return replace(
        system,
        learn=fixed,
        inputs=tuple(variable(v) for v in system.inputs),
        outputs=tuple(variable(v) for v in system.outputs),
    )


def _rules_concluding(system: ir.FuzzySystem) -> dict[str, list[int]]:
    """output name -> indices (system order, as in `Trace.firing`) of the rules concluding it."""
    found: dict[str, list[int]] = {}
    index = 0
    for block in system.rule_blocks:
        for rule in block.rules:
            for conclusion in rule.consequents:
                found.setdefault(conclusion.variable, []).append(index)
            index += 1
    return found


def _constraints(system: ir.FuzzySystem, binding: Binding) -> list[Constraint]:
    outputs = [v.name for v in system.outputs]
    found: list[Constraint] = []
    conditional = 0
    for number, constraint in enumerate(system.safety, start=1):
        if constraint.output not in outputs:
            raise FuzzcError(
                f"safety constraint on {constraint.output!r}, which is not an output",
                constraint.span,
            )
        action = binding.actions[outputs.index(constraint.output)]
        condition = None
        if constraint.condition is not None:
            condition, conditional = conditional, conditional + 1
        if action is None:
            continue  # limits an output that drives no action: nothing to clip
        lo, hi = constraint.bounds
        if constraint.op == "<=":
            lo = -math.inf
        elif constraint.op == ">=":
            hi = math.inf
        label = constraint.name or f"safety {number}"
        found.append(Constraint(label, action, lo, hi, condition))
    return found


# ------------------------------------------------------------------------------ the selector


class SelectorDistribution(Distribution):
    """A per-state choice between the actor's Gaussian and the rules' narrow Gaussian.

    The density is the mixture `p * N(actor_mean, actor_std) + (1 - p) * N(fuzzy_mean,
    fuzzy_std)` over the action vector, with p = the selector's probability of the actor, so
    `log_prob` is exact and PPO's ratio is right. `rsample` picks the component with a
    straight-through Gumbel-softmax, so a pathwise gradient (SAC's, through the critic) reaches
    the selector: that is the default estimator, being of lower variance and the only one SAC's
    reparameterised actor loss can use. `estimator="reinforce"` detaches the choice instead and
    leaves the selector to the score-function gradient of `log_prob` (unbiased, noisier), which is
    what PPO's likelihood-ratio objective uses in either case.
    """

    arg_constraints: dict[str, Any] = {}
    support = constraints.real_vector
    has_rsample = True

    def __init__(
        self,
        p_actor: Tensor,
        actor_mean: Tensor,
        actor_std: Tensor,
        fuzzy_mean: Tensor,
        fuzzy_std: Tensor,
        temperature: float = 1.0,
        estimator: str = "gumbel",
    ) -> None:
        self.p_actor = p_actor.clamp(1e-6, 1 - 1e-6)
        self.actor = Independent(Normal(actor_mean, actor_std), 1)
        self.fuzzy = Independent(Normal(fuzzy_mean, fuzzy_std), 1)
        self.temperature = temperature
        self.estimator = estimator
        super().__init__(actor_mean.shape[:-1], actor_mean.shape[-1:], validate_args=False)

    def log_prob(self, value: Tensor) -> Tensor:
        return torch.logaddexp(
            self.p_actor.log() + self.actor.log_prob(value),
            torch.log1p(-self.p_actor) + self.fuzzy.log_prob(value),
        )

    def _choice(self, shape: torch.Size) -> Tensor:
        logits = torch.stack([self.p_actor.log(), torch.log1p(-self.p_actor)], dim=-1)
        logits = logits.expand(*shape, *logits.shape)
        if self.estimator == "reinforce":
            pick = torch.distributions.Categorical(logits=logits.detach()).sample()
            return nn.functional.one_hot(pick, 2).to(logits.dtype)
        return nn.functional.gumbel_softmax(logits, tau=self.temperature, hard=True)

    def rsample(self, sample_shape: torch.Size = torch.Size()) -> Tensor:  # noqa: B008
        z = self._choice(sample_shape)
        a = self.actor.rsample(sample_shape)
        f = self.fuzzy.rsample(sample_shape)
        return z[..., :1] * a + z[..., 1:] * f

    def sample(self, sample_shape: torch.Size = torch.Size()) -> Tensor:  # noqa: B008
        with torch.no_grad():
            return self.rsample(sample_shape)

    def entropy(self) -> Tensor:
        # No closed form for a mixture: a one-sample estimate, differentiable through rsample.
        return -self.log_prob(self.rsample())

    @property
    def mode(self) -> Tensor:
        """The more probable component's mean (what an evaluation executes)."""
        pick = (self.p_actor >= 0.5).unsqueeze(-1)
        return torch.where(pick, self.actor.mean, self.fuzzy.mean)

    @property
    def mean(self) -> Tensor:
        p = self.p_actor.unsqueeze(-1)
        return p * self.actor.mean + (1 - p) * self.fuzzy.mean


# ------------------------------------------------------------- learning psi, and the way out


class FuzzyRegulariser:
    """`beta * L_reg + eta * L_interp` on the layer's rules, exactly as `fuzzc fit` computes them.

    L_reg keeps the learned sets readable (width, order among neighbours, inside the universe);
    L_interp is L1 sparsity on the rule weights that learn. Both are zero while the sets are as
    the author wrote them, so the regulariser only speaks once learning moves them.
    """

    def __init__(self, layer: FuzzyLayer, beta: float = 0.01, eta: float = 0.001) -> None:
        from fuzzc.learning.fit import SetGeometry, initial_order

        self.layer, self.beta, self.eta = layer, beta, eta
        system = layer.module.system
        self.order = initial_order(system)
        self.geometry = SetGeometry(layer.module, system)

    def __call__(self) -> Tensor:
        from fuzzc.learning.fit import learnable_weights
        from fuzzc.learning.losses import membership_complexity, rule_sparsity

        module = self.layer.module
        total = torch.zeros(())
        if self.beta:
            total = total + self.beta * membership_complexity(
                self.geometry.table(module), self.order
            ).to(torch.float32)
        if self.eta:
            total = total + self.eta * rule_sparsity(learnable_weights(module)).to(torch.float32)
        return total


def learned_system(layer: FuzzyLayer) -> ir.FuzzySystem:
    """The rule file with the learned parameters: the role copies folded back into its outputs.

    Inputs are shared by every role, so they come over as learned. An output takes the terms of
    its advisory copy (outputs that gating or supervisory blocks conclude on never learn, so all
    their copies are the original). Rule weights come from the block they belong to.
    """
    expanded = _shortest(layer.module.to_ir(), layer.module.dtype)
    copies = {v.name: v for v in expanded.outputs}
    outputs = []
    for variable in layer.system.outputs:
        learned = next(
            (
                copies[_copy_name(variable.name, role)]
                for role in ROLE_ORDER
                if _copy_name(variable.name, role) in copies
            ),
            None,
        )
        if learned is not None:  # the learned numbers, the file's own `learn` marks
            terms = tuple(
                replace(term, params=new.params, height=new.height)
                for term, new in zip(variable.terms, learned.terms, strict=True)
            )
            variable = replace(variable, terms=terms)
        outputs.append(variable)
    blocks = []
    for original, block in zip(layer.system.rule_blocks, expanded.rule_blocks, strict=True):
        rules = tuple(
            replace(rule, weight=new.weight)
            for rule, new in zip(original.rules, block.rules, strict=True)
        )
        blocks.append(replace(original, rules=rules))
    return replace(
        layer.system,
        inputs=expanded.inputs,
        outputs=tuple(outputs),
        rule_blocks=tuple(blocks),
    )


def _shortest(system: ir.FuzzySystem, dtype: torch.dtype) -> ir.FuzzySystem:
    """Learned float32 values as the shortest decimals that read back to the same float32.

    `-0.6960995` rather than `-0.6960995197296143`: the same number to a float32 module, and a
    file a person can read.
    """
    if dtype != torch.float32:
        return system
    import numpy as np

    def short(value: float) -> float:
        return float(str(np.float32(value))) if math.isfinite(value) else value

    def variable(v):  # type: ignore[no-untyped-def]
        terms = tuple(replace(t, params=tuple(short(x) for x in t.params)) for t in v.terms)
        return replace(v, terms=terms)

    blocks = tuple(
        replace(b, rules=tuple(replace(r, weight=short(r.weight)) for r in b.rules))
        for b in system.rule_blocks
    )
    return replace(
        system,
        inputs=tuple(variable(v) for v in system.inputs),
        outputs=tuple(variable(v) for v in system.outputs),
        rule_blocks=blocks,
    )


def rule_actions(layer: FuzzyLayer, features: Tensor) -> Tensor:
    """The executed action of the rules alone (a zero actor): what step 0 of training does."""
    with torch.no_grad():
        advice = layer.advise(features)
        n = features.shape[0]
        if layer.discrete:
            dist = layer.fuse_logits(features.new_zeros((n, layer.n_actions)), advice)
        else:
            zeros = features.new_zeros((n, layer.action_dim))
            dist = layer.fuse_gaussian(zeros, zeros, advice)
        return layer.shield(layer.deterministic(dist), advice).executed


__all__: Sequence[str] = (
    "ADVISORY_FUSIONS",
    "Advice",
    "FusionConfig",
    "FuzzyLayer",
    "FuzzyRegulariser",
    "learned_system",
    "SelectorDistribution",
    "Shield",
    "role_system",
    "rule_actions",
)
