"""Jang's step-size rule (fuzzc.learning.schedule) and a fit that follows it."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from fuzzc.errors import FuzzcError
from fuzzc.language.parser import parse
from fuzzc.learning.fit import FitConfig, FitInterrupted, fit, make_dataset
from fuzzc.learning.schedule import StepSizeRule, cosine_lr

RAMP = """
system ramp "y = x^2 from three sets"
input x [0, 1] learn
    term low    gaussian(0, 0.2)
    term medium gaussian(0.5, 0.2)
    term high   gaussian(1, 0.2)
end
output y [0, 1] learn
    term small  linear(x=0, constant=0.5)
    term middle linear(x=0, constant=0.5)
    term large  linear(x=0, constant=0.5)
    defuzzifier weighted_average takagi_sugeno
    default 0
end
rules shape
    if x is low then y is small
    if x is medium then y is middle
    if x is high then y is large
end
"""


def test_four_reductions_grow_the_step_once_then_the_rule_waits() -> None:
    rule = StepSizeRule(0.1)
    steps = [rule.update(e) for e in (5.0, 4.0, 3.0, 2.0)]
    assert steps == [0.1] * 4  # three reductions so far
    assert rule.update(1.0) == pytest.approx(0.11)
    # still reducing: the same run of reductions does not count again for three epochs
    assert [rule.update(e) for e in (0.9, 0.8, 0.7)] == [pytest.approx(0.11)] * 3
    assert rule.update(0.6) == pytest.approx(0.121)


def test_two_ups_and_downs_shrink_the_step() -> None:
    rule = StepSizeRule(0.1)
    steps = [rule.update(e) for e in (1.0, 2.0, 1.5, 2.5, 1.2)]  # up, down, up, down
    assert steps[-1] == pytest.approx(0.09) and steps[:-1] == [0.1] * 4
    flat = StepSizeRule(0.1)
    assert [flat.update(1.0) for _ in range(8)][-1] == 0.1  # no change: neither fires


def test_the_rule_rebuilt_from_its_errors_is_the_same_rule() -> None:
    errors = [3.0, 2.0, 1.5, 1.2, 1.0, 1.1, 0.9, 1.0, 0.8, 0.7, 0.6, 0.5, 0.4, 0.45]
    live = StepSizeRule(0.02)
    for error in errors[:9]:
        live.update(error)
    replayed = StepSizeRule(0.02, errors[:9])
    assert replayed.lr == live.lr
    assert [live.update(e) for e in errors[9:]] == [replayed.update(e) for e in errors[9:]]


def test_cosine_lr_ends_at_lr_final() -> None:
    assert cosine_lr(0.1, 0.01, 11, 0) == pytest.approx(0.1)
    assert cosine_lr(0.1, 0.01, 11, 10) == pytest.approx(0.001)


def _rows(n: int = 30) -> list[list[float]]:
    return [[i / (n - 1), (i / (n - 1)) ** 2] for i in range(n)]


def test_a_jang_fit_follows_the_rule_and_resumes_bit_identical(tmp_path: Path) -> None:
    system = parse(RAMP)
    data = make_dataset(system, ["x", "y"], _rows(), ["y"])
    config = FitConfig(
        epochs=12, lr=0.02, schedule="jang", patience=1000, checkpoint_every=3, val_fraction=0
    )
    unbroken = fit(system, data, config, run_dir=tmp_path / "a")
    errors = [h["train"] for h in unbroken.history]
    assert errors[-1] < errors[0]
    assert StepSizeRule(0.02, errors).lr != 0.02  # the rule moved the step in this run

    def stop_at_5(epoch: int, total: int, stats: dict[str, float]) -> None:
        if epoch == 5:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(FitInterrupted):
        fit(system, data, config, run_dir=tmp_path / "b", on_epoch=stop_at_5)
    resumed = fit(system, data, config, run_dir=tmp_path / "b", resume=True)
    assert resumed.learned == unbroken.learned and resumed.history == unbroken.history
    with pytest.raises(FuzzcError, match="--schedule"):
        FitConfig(schedule="step")


def test_fuzzc_fit_takes_the_schedule_flag(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from fuzzc.cli import app

    rules, data = tmp_path / "ramp.fz", tmp_path / "ramp.csv"
    rules.write_text(RAMP)
    data.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in _rows()))
    common = ["fit", str(rules), str(data), "--target", "y", "--epochs", "12", "--lr", "0.02"]
    common += ["--val-fraction", "0", "--method", "adam", "-q"]
    runner = CliRunner()
    texts, outputs = {}, {}
    for schedule in ("cosine", "jang"):
        out = tmp_path / f"{schedule}.fz"
        result = runner.invoke(app, [*common, "--schedule", schedule, "-o", str(out)])
        assert result.exit_code == 0, result.output
        texts[schedule], outputs[schedule] = out.read_text(), result.output
    config = FitConfig(epochs=12, lr=0.02, schedule="jang", val_fraction=0, method="adam")
    api = fit(parse(RAMP), make_dataset(parse(RAMP), ["x", "y"], _rows(), ["y"]), config)
    assert texts["jang"] != texts["cosine"]
    assert f"RMSE train {api.train_rmse:.6g}," in outputs["jang"]  # the flag reached the fit
    bad = runner.invoke(app, [*common, "--schedule", "step", "-o", str(tmp_path / "x.fz")])
    assert bad.exit_code == 1 and "--schedule" in bad.output and "Traceback" not in bad.output
