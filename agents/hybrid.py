"""A learner's policy fused with compiled rules: the policy object PPO and SAC train.

`FusedPolicy` wraps one of `networks`' policies (the actor, theta) and a `fusion.FuzzyLayer`
(the rules, psi) behind the interface the learners call (see ppo.py and sac.py):

- `distribution(obs, features)`: the fused distribution of the action (advisory fusion and
  gating inside it), so the learner's log-probabilities and entropies are the executed policy's;
- `execute(action, obs, features)`: the shield between the stored sample and the environment
  (supervisory overrides, then the safety section), with `-intervention_penalty` added to the
  reward of every step it changed;
- `param_groups(lr)`: the actor at the learner's rate, psi at `fuzzy_lr`;
- `regularization()`: `beta * L_reg + eta * L_interp` on the rules, as `fuzzc fit` uses them.

psi learns from the same rollouts as theta, through the fused distribution: PPO's clipped
surrogate differentiates `log_prob` with respect to both, which is the policy-gradient estimate
of -E[R] for psi. With `learn_fuzzy=False` (the paper's no-MF-learning ablation) the rules stay
as written. Warm start: the actor's output layer starts at exactly zero (a residual head), so with
additive fusion the first actions are the rules' (`fusion.rule_actions`); `warmup(steps)` holds
the actor and psi still while the critic learns the rules' values first.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import torch
from torch import Tensor, nn
from torch.distributions import Distribution

from fuzzc.agents.fusion import Advice, FuzzyLayer, FuzzyRegulariser
from fuzzc.agents.networks import GumbelCategorical


class FusedPolicy(nn.Module):
    """A learner's policy whose actions are fused with rules.

    PPO's CategoricalPolicy or GaussianPolicy (`distribution`), or SAC's SquashedGaussianPolicy
    (`sample`, `deterministic`).
    """

    def __init__(
        self,
        actor: nn.Module,
        layer: FuzzyLayer,
        *,
        fuzzy_lr: float | None = None,
        beta: float = 0.01,
        eta: float = 0.001,
        learn_fuzzy: bool = True,
        intervention_penalty: float = 0.0,
        residual: bool = True,
    ) -> None:
        super().__init__()
        self.actor, self.layer = actor, layer
        # The hot path's own references: a submodule read as an attribute goes through
        # nn.Module.__getattr__ (a fraction of a microsecond, several times a step).
        self.__dict__["_parts"] = (actor, layer)
        self.fuzzy_lr = fuzzy_lr
        self.learn_fuzzy = learn_fuzzy
        self.intervention_penalty = float(intervention_penalty)
        self.regulariser = FuzzyRegulariser(layer, beta, eta) if learn_fuzzy else None
        if not learn_fuzzy:
            layer.freeze()
        if residual:  # the actor's proposal starts at exactly zero: step 0 is the rules'
            head = getattr(actor, "logits", None) or getattr(actor, "mean", None)
            if isinstance(head, nn.Linear):
                nn.init.zeros_(head.weight)
                nn.init.zeros_(head.bias)
        # SAC explores with the fused policy from the first step (not uniformly at random), so
        # its first transitions are the rules' own (see sac.py, `explores_with_policy`).
        self.explores_with_policy = True
        # Counters live on a plain object: nn.Module's __setattr__ costs microseconds a call,
        # and these change on every step.
        self.tally = Tally()

    # ------------------------------------------------------------------ the learner's side
    def advise(self, obs: Tensor, features: Tensor | None, context: Tensor | None = None) -> Advice:
        layer = self.layer
        if context is not None:  # a learner's update: new rows, never shielded
            x = layer.binding.gather(obs, features)
            if layer.learns():  # the stored outputs are of earlier values
                return layer.advise(x, conditions=False)
            return layer.advise(x, outputs=context, conditions=False)
        # The rollout asks for the distribution, then executes the sample: one fuzzy forward.
        # An entry `context` made for the next observation (SAC stores it with the transition)
        # serves the next step too, if the rules' values have not moved since (an update).
        tally = self.tally
        cached = tally.advice
        if cached is not None and cached[0] is obs and cached[1] is features:
            if cached[3] is None:
                return cached[2]
            if cached[3] == layer.values_stamp():
                tally.advice = (obs, features, cached[2], None)
                return cached[2]
        x = layer.binding.gather(obs, features)
        if not torch.is_grad_enabled():  # only an action to execute needs the conditions
            advice = layer.advise(x)
            tally.advice = (obs, features, advice, None)
            return advice
        return layer.advise(x, conditions=False)

    # A learner may store `context(obs, features)` (the rules' outputs for those rows, as the
    # rollout's own forward computed them: `context_width` columns) with its transitions and
    # pass it back with the same rows (`context=`): where nothing in the rules learns (no
    # gradient through them, and their values have not moved since), the update then skips the
    # fuzzy forward. Where they learn, the context is ignored and the rules run with a graph.
    @property
    def context_width(self) -> int:
        layer = self.layer
        # Biased Discrete logits (`FuzzyLayer.logit_plan`) keep their bias columns too: the
        # update then adds them to the logits instead of recomputing them from the outputs.
        return layer.context_width + (layer.n_actions if layer.logit_plan else 0)

    @property
    def context_of_next(self) -> bool:
        """Whether a learner may also ask `context` for each transition's next observation
        (SAC keeps it for its target's draw; the next step's action then reuses it). Not where
        an output locks its previous value: there every evaluation moves the rules' state."""
        return not any(v.lock_previous for v in self.layer.system.outputs)

    def context(self, obs: Tensor, features: Tensor | None) -> Tensor:
        layer = self._parts[1]
        if layer.logit_plan is not None:
            block = self.tally.block
            if block is not None and block[0] is obs and block[1] is features:
                return block[2]
            outputs = self.advise(obs, features).outputs
            assert outputs is not None
            return torch.cat([outputs, layer.logit_bias(outputs)], dim=1)
        cached = self.tally.advice
        fresh = cached is None or cached[0] is not obs or cached[1] is not features
        advice = self.advise(obs, features)
        if fresh and not torch.is_grad_enabled():  # the next observation's: check before use
            self.tally.advice = (obs, features, advice, self.layer.values_stamp())
        outputs = advice.outputs
        assert outputs is not None
        return outputs

    def forward(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        return self.actor(obs, features)

    # SAC's actor (a squashed Gaussian): a fused reparameterised draw, and the mean action.
    def sample(
        self, obs: Tensor, features: Tensor | None = None, context: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        advice = self.advise(obs, features, context)
        action, log_prob = self.actor.sample(obs, features)
        return self.layer.fuse_sample(action, log_prob, advice, self.actor.action_bias)

    def deterministic(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        advice = self.advise(obs, features)
        action = self.actor.deterministic(obs, features)
        zeros = action.new_zeros(action.shape[0])
        fused = self.layer.fuse_sample(action, zeros, advice, self.actor.action_bias)[0]
        if not torch.is_grad_enabled():
            self._note(fused, action, discrete=False)
        return fused

    def distribution(
        self, obs: Tensor, features: Tensor | None = None, context: Tensor | None = None
    ) -> Distribution:
        layer = self._parts[1]
        if layer.logit_plan is not None:
            fused = self._biased(obs, features, context)
            if fused is not None:
                return fused
            if context is not None:
                context = context[:, : layer.context_width]
        advice = self.advise(obs, features, context)
        proposal = self.actor(obs, features)
        if self.layer.discrete:
            dist = self.layer.fuse_logits(proposal, advice)
            if not torch.is_grad_enabled():
                self._note(dist.logits, proposal, discrete=True)
            return dist
        dist = self.layer.fuse_gaussian(proposal, self.actor.log_std, advice)
        if not torch.is_grad_enabled():
            self._note(dist.mean, proposal, discrete=False)
        return dist

    def _biased(
        self, obs: Tensor, features: Tensor | None, context: Tensor | None
    ) -> Distribution | None:
        """`distribution` for logits that advisory rules alone bias (`FuzzyLayer.logit_plan`):
        the actor's logits plus lambda * bias, the same numbers `fuse_logits` gives, in one
        addition. A rollout step takes the bias from the rules' floats (`logit_rows`), an
        update from the stored context where nothing in the rules learns. None: the general
        path."""
        actor, layer = self._parts
        if context is not None:
            if layer.learns():
                return None
            bias = context[:, layer.context_width :]
            lam = layer._lambda()
            shift = bias if lam == 1.0 else lam * bias
            return GumbelCategorical(actor(obs, features) + shift)
        if torch.is_grad_enabled():
            return None
        found = layer.logit_rows(layer.binding.gather(obs, features))
        if found is None:
            return None
        shift, context = found
        self.tally.block = (obs, features, context)
        proposal = actor(obs, features)
        dist = GumbelCategorical(proposal + shift)
        self._note(dist.logits, proposal, discrete=True)
        return dist

    def _note(self, fused: Tensor, proposal: Tensor, discrete: bool) -> None:
        """Count a step's |fused - proposal| (Discrete: the fused policy's argmax against the
        actor's own), as `_measure` does; the arithmetic waits until the tally is read (a
        trainer that resets the tally at each report never pays it). Where `_measure` is
        replaced on this instance (an evaluation that looks at every step's change), it gets
        each step's change at once."""
        measure = self.__dict__.get("_measure")
        if measure is not None:
            measure(_change(fused, proposal, discrete))
            return
        tally = self.tally
        tally.pending.append((fused, proposal, discrete))
        tally.contributions += proposal.shape[0] if discrete else proposal.numel()
        if len(tally.pending) >= 1024:
            tally.fold()

    def _measure(self, change: Tensor) -> None:
        tally = self.tally
        # The step's sum stays a tensor (no .item() per step); folded into the total now and
        # then and when read.
        tally.pending.append(change.sum())
        tally.contributions += change.numel()
        if len(tally.pending) >= 1024:
            tally.fold()

    def contribution_size(self) -> float:
        """Mean |fused - proposal| per action dimension (Discrete: share of changed argmaxes)."""
        tally = self.tally
        tally.fold()
        return tally.contribution / tally.contributions if tally.contributions else 0.0

    def execute(
        self, action: Tensor, obs: Tensor, features: Tensor | None
    ) -> tuple[Tensor, Tensor | None]:
        tally = self.tally
        if self._parts[1].shield_never_acts:  # a Discrete sample is an index the shield keeps
            tally.steps += int(action.shape[0])
            return action, None
        advice = self.advise(obs, features)
        sample = action.reshape(-1, 1).float() if self.layer.discrete else action
        shield = self.layer.shield(sample, advice)
        tally.steps += int(shield.executed.shape[0])
        executed = shield.executed
        if self.layer.discrete:
            executed = executed[:, 0].to(torch.int64)
        if not shield.interventions:  # nothing changed: no penalty (adding 0 changes nothing)
            return executed, None
        for record in shield.interventions:
            tally.interventions[record["by"]] += 1
        intervened = shield.intervened
        tally.intervened += int(intervened.sum())
        penalty = None
        if self.intervention_penalty:
            penalty = -self.intervention_penalty * intervened.float()
        return executed, penalty

    def param_groups(self, lr: float) -> list[dict[str, Any]]:
        actor = [p for p in self.actor.parameters() if p.requires_grad]
        groups: list[dict[str, Any]] = [{"params": actor, "lr": lr}]
        fuzzy = self.layer.fuzzy_parameters() if self.learn_fuzzy else []
        if fuzzy:
            groups.append({"params": fuzzy, "lr": self.fuzzy_lr if self.fuzzy_lr else lr})
        return groups

    def regularization(self) -> Tensor:
        # Where nothing in the rules learns now (none marked, or held by a warm-up), the
        # regulariser has no gradient to give (and is 0 for sets as written): skip its 2-6 ms.
        if self.regulariser is None or not self.layer.learning():
            return torch.zeros(())
        return self.regulariser()

    # ------------------------------------------------------------------------ the trainer's side
    def warmup(self, holding: bool) -> None:
        """Hold the actor and psi still (True) while the critic warms up; release (False)."""
        for parameter in self.actor.parameters():
            parameter.requires_grad_(not holding)
        if self.learn_fuzzy:
            for parameter in self.layer.fuzzy_parameters():
                parameter.requires_grad_(not holding)

    def intervention_share(self) -> float:
        """Share of executed steps (so far) on which the shield changed the action."""
        tally = self.tally
        return tally.intervened / tally.steps if tally.steps else 0.0


class Tally:
    """What a fused policy counts while it acts (reset by the trainer where it reports)."""

    def __init__(self) -> None:
        self.steps = 0  # executed rows
        self.intervened = 0  # rows the shield changed
        self.interventions: Counter[str] = Counter()  # by block or constraint
        self.contribution = 0.0  # sum of |fused - proposal|
        # Steps' sums not yet in `contribution`, or what they are the sums of (`_note`).
        self.pending: list[Tensor | tuple[Tensor, Tensor, bool]] = []
        self.contributions = 0  # how many values that sum has
        # The last no-grad advice: (obs, features, advice, the layer's values stamp where it
        # was made for a later step, None where for this one).
        self.advice: tuple[Tensor, Tensor | None, Advice, list[int] | None] | None = None
        # The last rollout step's `FuzzyLayer.logit_rows`: (obs, features, block).
        self.block: tuple[Tensor, Tensor | None, Tensor] | None = None

    def fold(self) -> None:
        if self.pending:
            with torch.no_grad():
                sums = _step_sums(self.pending)
            self.contribution += float(torch.stack(sums).sum(dtype=torch.float64))
            self.pending = []

    def reset(self) -> None:
        advice, block = self.advice, self.block
        self.__init__()  # type: ignore[misc]
        self.advice, self.block = advice, block


def _change(fused: Tensor, proposal: Tensor, discrete: bool) -> Tensor:
    """A step's fuzzy contribution per value: |fused - proposal|, or for Discrete actions 1
    where the fused policy's most likely action is not the actor's (fused: its log-probs)."""
    if discrete:
        own = proposal.argmax(dim=-1)
        return (fused.softmax(dim=-1).argmax(dim=-1) != own).float().unsqueeze(-1)
    return (fused - proposal).abs()


def _step_sums(pending: list[Tensor | tuple[Tensor, Tensor, bool]]) -> list[Tensor]:
    """Each pending step's sum of changes, in step order; the noted steps of one shape in a
    few batched ops (each row's numbers computed exactly as for its step alone)."""
    sums: list[Tensor | None] = [item if isinstance(item, Tensor) else None for item in pending]
    noted: dict[tuple[Any, ...], list[int]] = {}
    for index, item in enumerate(pending):
        if not isinstance(item, Tensor):
            fused, proposal, discrete = item
            key = (discrete, tuple(fused.shape), tuple(proposal.shape))
            noted.setdefault(key, []).append(index)
    for (discrete, _, _), indices in noted.items():
        items = [pending[i] for i in indices]
        fused = torch.stack([item[0] for item in items])  # type: ignore[index]
        proposal = torch.stack([item[1] for item in items])  # type: ignore[index]
        change = _change(fused, proposal, discrete)
        for i, total in zip(indices, change.flatten(1).sum(dim=1).unbind(), strict=True):
            sums[i] = total
    return [total for total in sums if total is not None]
