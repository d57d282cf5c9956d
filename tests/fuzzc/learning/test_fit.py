"""fuzzc fit: the loss falls, only learnable parameters move, runs repeat, and resume is exact."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from fuzzc.cli import app
from fuzzc.errors import FuzzcError
from fuzzc.language.parser import parse
from fuzzc.learning.checkpoint import load_checkpoint
from fuzzc.learning.fit import FitConfig, FitInterrupted, fit, make_dataset, read_table, split

RULES = """
system ramp "y = x^2 from three sets"
input x [0, 1] learn
    term low    triangle(0, 0, 0.5)
    term medium triangle(0, 0.5, 1)
    term high   triangle(0.5, 1, 1) fixed
end
output y [0, 1] learn
    term small  constant(0.5)
    term middle constant(0.5)
    term large  constant(0.5)
    defuzzifier weighted_average takagi_sugeno
    default 0
end
rules shape
    if x is low then y is small with 0.9 learn
    if x is medium then y is middle
    if x is high then y is large
end
"""


def _data(n: int = 40) -> tuple[list[str], list[list[float]]]:
    xs = [i / (n - 1) for i in range(n)]
    return ["x", "y"], [[x, x * x] for x in xs]


def _fit(tmp_path: Path | None = None, **settings):  # type: ignore[no-untyped-def]
    system = parse(RULES)
    header, rows = _data()
    dataset = make_dataset(system, header, rows, ["y"])
    config = FitConfig(**{"epochs": 60, "lr": 0.05, "patience": 1000, **settings})
    return fit(system, dataset, config, run_dir=tmp_path)


def test_fit_lowers_the_error_and_moves_only_learnable_parameters() -> None:
    # Adam: hybrid (the default here) solves the constants in its first epoch (test_hybrid.py)
    before = _fit(epochs=1, method="adam")
    after = _fit(method="adam")
    assert after.train_rmse < 0.5 * before.train_rmse
    assert after.learned.input("x").term("high") == parse(RULES).input("x").term("high")
    assert after.learned.input("x").term("medium") != parse(RULES).input("x").term("medium")
    weights = [r.weight for r in after.learned.rule_blocks[0].rules]
    assert weights[0] != 0.9 and weights[1:] == [1.0, 1.0]  # only the rule marked learn moved


def test_same_seed_same_result_other_seed_other_split() -> None:
    assert _fit(epochs=20).learned == _fit(epochs=20).learned
    assert not torch.equal(split(40, 0.2, 0)[1], split(40, 0.2, 1)[1])


def test_early_stopping_keeps_the_best_epoch() -> None:
    result = _fit(epochs=400, patience=5, lr=0.2)
    assert result.stopped_early
    assert result.epochs - result.best_epoch == 5
    assert result.best_loss == min(h["val"] for h in result.history)


def test_sigterm_then_resume_ends_bit_identical(tmp_path: Path) -> None:
    unbroken = _fit(tmp_path / "a", epochs=30, checkpoint_every=7)
    system = parse(RULES)
    dataset = make_dataset(system, *_data(), ["y"])
    config = FitConfig(epochs=30, lr=0.05, patience=1000, checkpoint_every=7)

    def stop_at_12(epoch: int, total: int, stats: dict[str, float]) -> None:
        if epoch == 12:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(FitInterrupted, match="after epoch 12"):
        fit(system, dataset, config, run_dir=tmp_path / "b", on_epoch=stop_at_12)
    assert load_checkpoint(tmp_path / "b").epoch == 12
    resumed = fit(system, dataset, config, run_dir=tmp_path / "b", resume=True)
    assert resumed.learned == unbroken.learned
    assert resumed.history == unbroken.history
    assert load_checkpoint(tmp_path / "b").finished


def test_resume_refuses_other_settings_or_data(tmp_path: Path) -> None:
    _fit(tmp_path, epochs=3)
    system = parse(RULES)
    with pytest.raises(FuzzcError, match="settings differ.*lr"):
        fit(
            system,
            make_dataset(system, *_data(), ["y"]),
            FitConfig(epochs=3, lr=0.1, patience=1000),
            run_dir=tmp_path,
            resume=True,
        )
    with pytest.raises(FuzzcError, match="different data"):
        fit(
            system,
            make_dataset(system, *_data(30), ["y"]),
            FitConfig(epochs=3, lr=0.05, patience=1000),
            run_dir=tmp_path,
            resume=True,
        )
    with pytest.raises(FuzzcError, match="no checkpoint"):
        fit(
            system,
            make_dataset(system, *_data(), ["y"]),
            FitConfig(),
            run_dir=tmp_path / "none",
            resume=True,
        )


@pytest.mark.parametrize(
    ("targets", "message"),
    [
        ([], "at least one"),
        (["speed"], "no column"),
        (["q=y"], "no output 'q'"),
        (["y", "y"], "twice"),
    ],
)
def test_target_errors(targets: list[str], message: str) -> None:
    with pytest.raises(FuzzcError, match=message):
        make_dataset(parse(RULES), *_data(), targets)


def test_missing_input_column_and_bad_values(tmp_path: Path) -> None:
    with pytest.raises(FuzzcError, match="no column for input"):
        make_dataset(parse(RULES), ["u", "y"], [[0.0, 0.0]], ["y"])
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n0.1,0.2\n0.3,oops\n")
    with pytest.raises(FuzzcError, match=r"bad.csv:3: not a number"):
        read_table(bad)
    bad.write_text("x,y\n0.1\n")
    with pytest.raises(FuzzcError, match=r"bad.csv:2: 1 values"):
        read_table(bad)
    with pytest.raises(FuzzcError, match="NaN or infinite"):
        make_dataset(parse(RULES), ["x", "y"], [[float("nan"), 0.0]], ["y"])


def test_invalid_settings_name_the_flag() -> None:
    with pytest.raises(FuzzcError, match="--val-fraction"):
        FitConfig(val_fraction=1.5)
    with pytest.raises(FuzzcError, match="--lr"):
        FitConfig(lr=0)


def test_nothing_to_learn_is_an_error() -> None:
    fixed = parse(RULES.replace(" learn\n", "\n").replace(" with 0.9 learn", ""))
    with pytest.raises(FuzzcError, match="nothing to learn"):
        fit(fixed, make_dataset(fixed, *_data(), ["y"]), FitConfig(epochs=1))


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-c", "from fuzzc.cli import main; main()", *args]


def test_killed_fit_resumes_to_the_unbroken_result(tmp_path: Path) -> None:
    """SIGKILL a `fuzzc fit` process mid-run; `--resume` must end where an unbroken run ends."""
    rules, data = tmp_path / "ramp.fz", tmp_path / "ramp.csv"
    rules.write_text(RULES)
    header, rows = _data()
    data.write_text("\n".join([",".join(header), *(",".join(map(repr, r)) for r in rows)]) + "\n")
    common = [str(rules), str(data), "--target", "y", "--epochs", "80", "--lr", "0.05"]
    common += ["--checkpoint-every", "3", "-q"]

    # The killed run is a real process (SIGKILL leaves no chance to clean up); the unbroken and
    # resumed runs can stay in this process, which keeps the test fast.
    learned, run = tmp_path / "learned.fz", tmp_path / "learned.run"
    process = subprocess.Popen(_cli("fit", *common, "-o", str(learned)))
    deadline = time.monotonic() + 60
    while not (run / "last.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not learned.exists(), "the run finished before it could be killed"
    killed_at = load_checkpoint(run).epoch
    assert 0 < killed_at < 80

    runner = CliRunner()
    resumed = runner.invoke(app, ["fit", *common, "-o", str(learned), "--resume"])
    assert resumed.exit_code == 0, resumed.output
    unbroken = tmp_path / "unbroken.fz"
    result = runner.invoke(app, ["fit", *common, "-o", str(unbroken)])
    assert result.exit_code == 0, result.output
    assert learned.read_text() == unbroken.read_text()
    assert load_checkpoint(run).history == load_checkpoint(tmp_path / "unbroken.run").history


def test_fit_command_reports_bad_input_without_traceback(tmp_path: Path) -> None:
    rules, data = tmp_path / "ramp.fz", tmp_path / "ramp.csv"
    rules.write_text(RULES)
    data.write_text("x,y\n0.1,0.2\n")
    result = CliRunner().invoke(
        app, ["fit", str(rules), str(data), "--target", "speed", "-o", str(tmp_path / "o.fz")]
    )
    assert result.exit_code == 1
    assert "no column 'speed'" in result.output and "Traceback" not in result.output


def test_fit_command_writes_a_file_that_checks_and_simplifies(tmp_path: Path) -> None:
    from fuzzc.api import load_system

    rules, data, out = tmp_path / "ramp.fz", tmp_path / "ramp.csv", tmp_path / "out.fz"
    rules.write_text(RULES)
    header, rows = _data()
    data.write_text("\n".join([",".join(header), *(",".join(map(repr, r)) for r in rows)]) + "\n")
    args = ["fit", str(rules), str(data), "-t", "y", "-o", str(out), "--epochs", "5", "-q"]
    result = CliRunner().invoke(app, [*args, "--simplify"])
    assert result.exit_code == 0, result.output
    assert "simplify:" in result.output and "RMSE train" in result.output
    assert load_system(out).name == "ramp"
    assert (tmp_path / "out.run" / "last.pt").is_file()


def test_set_geometry_matches_the_shapes_of_the_learned_sets() -> None:
    from fuzzc.compiler.compile import compile_system
    from fuzzc.learning import shapes
    from fuzzc.learning.fit import SetGeometry

    system = parse(RULES)
    module = compile_system(system, mode="smooth")
    with torch.no_grad():
        for parameter in module.parameters():
            parameter.add_(0.1)
    table = SetGeometry(module, system).table(module)
    learned = module.to_ir()
    for (variable, term), centre, width in zip(table.names, table.centre, table.width, strict=True):
        t = learned.variable(variable).term(term)
        assert centre.item() == pytest.approx(shapes.centre(t.kind, t.params), abs=1e-5)
        expected = shapes.width(t.kind, t.params)
        if expected is None:
            assert torch.isnan(width)
        else:
            assert width.item() == pytest.approx(expected, abs=1e-5)
    assert table.names[:3] == (("x", "low"), ("x", "medium"), ("x", "high"))
    assert table.learnable.tolist()[:3] == [True, True, False]


def test_targets_map_columns_to_outputs() -> None:
    two = parse(
        RULES.replace(
            "rules shape",
            "output z [0, 1]\n    term c constant(0.5)\n    defuzzifier weighted_average\n"
            "    default 0\nend\nrules shape",
        )
    )
    header = ["x", "height", "y"]
    rows = [[0.1, 0.7, 0.2], [0.3, 0.8, 0.4]]
    data = make_dataset(two, header, rows, ["z=height", "y"])
    assert data.outputs == ("z", "y")
    assert data.targets.tolist() == [[0.7, 0.2], [0.8, 0.4]]
    assert data.inputs.tolist() == [[0.1], [0.3]]
    with pytest.raises(FuzzcError, match="no output 'height'"):
        make_dataset(two, header, rows, ["height"])  # two outputs: the name must say which


# --------------------------------------------------------------- process state and interrupts


def test_fit_leaves_torch_threads_and_random_state_as_it_found_them(tmp_path: Path) -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(3)  # fit runs with --threads 1
    try:
        torch.manual_seed(1234)
        state = torch.random.get_rng_state()
        _fit(epochs=2)
        assert torch.get_num_threads() == 3
        assert torch.equal(torch.random.get_rng_state(), state)
        # ... also when the fit ends in an error after seeding, or is interrupted
        fixed = parse(RULES.replace(" learn\n", "\n").replace(" with 0.9 learn", ""))
        with pytest.raises(FuzzcError, match="nothing to learn"):
            fit(fixed, make_dataset(fixed, *_data(), ["y"]), FitConfig(epochs=1))
        assert torch.get_num_threads() == 3
        assert torch.equal(torch.random.get_rng_state(), state)

        def stop(epoch: int, total: int, stats: dict[str, float]) -> None:
            os.kill(os.getpid(), signal.SIGTERM)

        with pytest.raises(FitInterrupted):
            _fit_with(tmp_path, stop)
        assert torch.get_num_threads() == 3
        assert torch.equal(torch.random.get_rng_state(), state)
    finally:
        torch.set_num_threads(threads)


def _fit_with(run_dir: Path, on_epoch):  # type: ignore[no-untyped-def]
    system = parse(RULES)
    dataset = make_dataset(system, *_data(), ["y"])
    config = FitConfig(epochs=30, lr=0.05, patience=1000, checkpoint_every=7)
    return fit(system, dataset, config, run_dir=run_dir, on_epoch=on_epoch)


def test_ctrl_c_stops_after_the_epoch_and_says_how_to_resume(tmp_path: Path) -> None:
    def interrupt_at_5(epoch: int, total: int, stats: dict[str, float]) -> None:
        if epoch == 5:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(
        FitInterrupted, match=f"after epoch 5; resume with --resume from {tmp_path}"
    ):
        _fit_with(tmp_path, interrupt_at_5)
    assert load_checkpoint(tmp_path).epoch == 5
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored
    resumed = fit(
        parse(RULES),
        make_dataset(parse(RULES), *_data(), ["y"]),
        FitConfig(epochs=30, lr=0.05, patience=1000, checkpoint_every=7),
        run_dir=tmp_path,
        resume=True,
    )
    assert resumed.learned == _fit_with(tmp_path / "unbroken", None).learned


def test_a_second_ctrl_c_stops_at_once(tmp_path: Path) -> None:
    def interrupt_twice(epoch: int, total: int, stats: dict[str, float]) -> None:
        if epoch == 3:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        _fit_with(tmp_path, interrupt_twice)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_fit_command_on_ctrl_c_prints_how_to_resume(tmp_path: Path) -> None:
    import threading

    rules, data = tmp_path / "ramp.fz", tmp_path / "ramp.csv"
    rules.write_text(RULES)
    header, rows = _data()
    data.write_text("\n".join([",".join(header), *(",".join(map(repr, r)) for r in rows)]) + "\n")
    run = tmp_path / "o.run"  # next to -o o.fz

    def interrupt_once_checkpointed() -> None:  # only once fit's handler is in place
        deadline = time.monotonic() + 60
        while not (run / "last.pt").exists() and time.monotonic() < deadline:
            time.sleep(0.005)
        os.kill(os.getpid(), signal.SIGINT)

    sender = threading.Thread(target=interrupt_once_checkpointed)
    sender.start()
    args = ["fit", str(rules), str(data), "--target", "y", "--epochs", "100000"]
    args += ["--patience", "100000", "--checkpoint-every", "1", "-q", "-o", str(tmp_path / "o.fz")]
    result = CliRunner().invoke(app, args)
    sender.join()
    assert result.exit_code == 1, result.output
    assert f"resume with --resume from {run}" in " ".join(result.output.split())
    assert "Traceback" not in result.output and not (tmp_path / "o.fz").exists()


# ----------------------------------------------------------------------------- reading CSV


def test_nan_names_the_csv_line_and_column(tmp_path: Path) -> None:
    table = tmp_path / "data.csv"
    table.write_text("x,y,note\n0.1,0.01,1\n\n0.2,nan,2\n0.3,0.09,inf\n")
    header, rows = read_table(table)
    system = parse(RULES)
    with pytest.raises(FuzzcError) as caught:
        make_dataset(system, header, rows, ["y"], where=str(table))
    # line 4: the blank line 3 is skipped but counted
    assert str(caught.value) == (
        f"{table}:4: NaN or infinite value in column 'y' (nan); fit needs finite numbers"
    )
    with pytest.raises(FuzzcError, match=r"data: row 2: NaN or infinite value in column 'x'"):
        make_dataset(system, ["x", "y"], [[0.0, 0.0], [float("-inf"), 0.0]], ["y"])
    # a column fit does not read may hold anything
    fine = make_dataset(system, header, [rows[0]], ["y"], where=str(table))
    assert fine.inputs.tolist() == [[0.1]] and fine.targets.tolist() == [[0.01]]


def test_a_column_named_twice_is_an_error(tmp_path: Path) -> None:
    table = tmp_path / "data.csv"
    table.write_text("x,y,x\n0.1,0.01,0.5\n")
    with pytest.raises(FuzzcError) as caught:
        read_table(table)
    assert str(caught.value) == f"{table}:1: column 'x' appears twice (columns 1 and 3)"
    with pytest.raises(FuzzcError, match="column 'y' appears twice"):
        make_dataset(parse(RULES), ["x", "y", "y"], [[0.1, 0.2, 0.3]], ["y"])


def test_a_byte_order_mark_is_skipped(tmp_path: Path) -> None:
    table = tmp_path / "excel.csv"
    table.write_bytes(b"\xef\xbb\xbfx,y\r\n0.5,0.25\r\n")
    header, rows = read_table(table)
    assert header == ["x", "y"] and rows == [[0.5, 0.25]] and rows.lines == [2]
