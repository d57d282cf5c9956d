"""Complete one run directory, whatever state an earlier, interrupted attempt left it in.

A run is finished when `run.json` exists and names the same settings: it is written last, after
`evaluation.json` (final, no shift), `evaluation_shift.json` (final, with the task's shift) and
`evaluations.csv` (the curve). Otherwise:

- training finished (evaluation.json there) but not the shifted evaluation: only that runs;
- a checkpoint of the same settings: training resumes from it (`fuzzc train --resume`);
- anything else (no checkpoint yet, or other settings): the run is redone (`--force`).

Runs in any process: the local pool's workers and Ray's call `complete` with a `plan.Run`.
"""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path
from typing import Any

from fuzzc.agents.experiments.plan import Run, train_config
from fuzzc.files import write_atomic

RUN_MARKER = "run.json"
SHIFTED = "evaluation_shift.json"


def rules_digest(run: Run) -> str:
    """The rule file's text, hashed: an edited file is another run, though its path is not."""
    import hashlib

    if run.task.rules is None:
        return ""
    return hashlib.sha256(Path(run.task.rules).read_bytes()).hexdigest()


def fingerprint(run: Run) -> dict[str, Any]:
    """The settings that make a run what it is (not where it lies), the rules' text included."""
    if run.variant == "rules":
        task = run.task
        return {
            "variant": "rules",
            "env_id": task.env,
            "rules": str(task.rules),
            "rules_sha256": rules_digest(run),
            "seed": run.seed,
            "steps": run.steps,
            "episodes": task.final_episodes,
            "shift": task.shift,
            "env_kwargs": dict(task.env_kwargs),
        }
    data = train_config(run).to_data()
    data.pop("out")
    return {
        "variant": run.variant,
        **data,
        "rules_sha256": rules_digest(run),
        "shift_evaluated": run.task.shift,
    }


def finished(run: Run) -> bool:
    marker = run.out / RUN_MARKER
    if not marker.exists():
        return False
    try:
        stored = json.loads(marker.read_text(encoding="utf-8"))
    except ValueError:
        return False
    same = alike(stored.get("fingerprint", {}), json.loads(json.dumps(fingerprint(run))))
    return same and (run.out / "evaluation.json").exists() and (run.out / SHIFTED).exists()


def complete(run: Run) -> dict[str, Any]:
    """Finish `run` (train, evaluate, mark); returns what was done and how long it took."""
    if finished(run):
        return {"label": run.label, "done": "skipped", "wall_s": 0.0}
    started = time.perf_counter()
    (run.out / RUN_MARKER).unlink(missing_ok=True)
    done = _rules(run) if run.variant == "rules" else _trained(run)
    wall = time.perf_counter() - started
    record = {"label": run.label, "fingerprint": fingerprint(run), "done": done, "wall_s": wall}
    write_atomic(run.out / RUN_MARKER, json.dumps(record, indent=2) + "\n")
    return {"label": run.label, "done": done, "wall_s": wall}


def _trained(run: Run) -> str:
    from fuzzc.agents.train import EVAL_SEED_OFFSET, evaluate_agent, load_run, train

    config = train_config(run)
    out = run.out
    stored = _stored_config(out)
    wanted = config.to_data()
    same = stored is not None and alike(_without_out(stored), _without_out(wanted))
    # The run directory's rules.fz is the file it trained on: an edited file retrains.
    kept = out / "rules.fz"
    if same and config.rules is not None:  # drl runs hold no rules
        same = kept.exists() and kept.read_text("utf-8") == Path(config.rules).read_text("utf-8")
    if same and (out / "evaluation.json").exists():
        done = "evaluated"
    elif same and (out / "checkpoint.pt").exists():
        train(config, resume=True, argv=["fuzzc", "experiment", str(out)])
        done = "resumed"
    else:
        train(config, force=True, argv=["fuzzc", "experiment", str(out)])
        done = "trained"
    config, agent = load_run(out)
    try:
        shifted = evaluate_agent(
            agent,
            config,
            run.task.final_episodes,
            run.seed + EVAL_SEED_OFFSET,
            shift=run.task.shift,
        )
    finally:
        agent.learner.close()
    write_atomic(out / SHIFTED, json.dumps(shifted, indent=2) + "\n")
    return done


def _defaults() -> dict[str, Any]:
    import dataclasses

    from fuzzc.agents.train import TrainConfig

    found = {}
    for f in dataclasses.fields(TrainConfig):
        if f.default is not dataclasses.MISSING:
            found[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            found[f.name] = f.default_factory()
    return json.loads(json.dumps(found, default=str))


def alike(stored: dict[str, Any], wanted: dict[str, Any]) -> bool:
    """The same settings, where a key only one side has holds its default: a TrainConfig field
    added later (with a default) does not make every finished run look foreign."""
    defaults = _defaults()
    missing = object()
    for key in stored.keys() | wanted.keys():
        old, new = stored.get(key, missing), wanted.get(key, missing)
        if old == new:
            continue
        other = new if old is missing else old if new is missing else missing
        if other is missing or key not in defaults or other != defaults[key]:
            return False
    return True


def _stored_config(out: Path) -> dict[str, Any] | None:
    try:
        return json.loads((out / "config.json").read_text(encoding="utf-8"))["config"]
    except (OSError, ValueError, KeyError):
        return None


def _without_out(data: dict[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps({k: v for k, v in data.items() if k != "out"}))


def _rules(run: Run) -> str:
    """The static rules: final evaluations without and with the shift, and a flat curve (the
    rules do not learn, so every point of their curve is their final value)."""
    from fuzzc.agents.episodes import run_rules
    from fuzzc.agents.train import EVAL_SEED_OFFSET, summarise_metrics
    from fuzzc.language.source import load_system

    task = run.task
    assert task.rules is not None
    system = load_system(task.rules)
    run.out.mkdir(parents=True, exist_ok=True)
    seed = run.seed + EVAL_SEED_OFFSET
    results = {}
    for name, shift in (("evaluation.json", "none"), (SHIFTED, task.shift)):
        report = run_rules(
            system, task.env, task.final_episodes, seed, shift, env_kwargs=dict(task.env_kwargs)
        )
        results[name] = {
            "env_id": task.env,
            "episodes": task.final_episodes,
            "seed": seed,
            "shift": shift,
            "metrics": summarise_metrics(report.episodes),
            "intervention_share": None,  # run_rules clips with the safety section uncounted
            "interventions": {},
            "fuzzy_contribution": None,
            "fuzzy_large_share": 1.0,  # every decision is the rules'
        }
    final = results["evaluation.json"]
    text = io.StringIO()
    names = list(final["metrics"])
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["step", *names, "intervention_share", "fuzzy_contribution"])
    for step in (0, run.steps):
        means = [final["metrics"][n]["mean"] for n in names]
        writer.writerow([step, *("" if m is None else m for m in means), "", ""])
    write_atomic(run.out / "evaluations.csv", text.getvalue())
    write_atomic(run.out / "rules.fz", task.rules.read_text(encoding="utf-8"))
    for name, result in results.items():
        write_atomic(run.out / name, json.dumps(result, indent=2) + "\n")
    return "evaluated"
