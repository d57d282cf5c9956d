"""Checkpoints: plain data round trip, atomic writes, pickled code refused."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import pytest
import torch

from fuzzc.errors import FuzzcError
from fuzzc.ir import FuzzySystem, InputVariable, Term
from fuzzc.learning.checkpoint import Checkpoint, load_checkpoint, save_checkpoint


def _system() -> FuzzySystem:
    x = InputVariable("x", 0.0, 1.0, (Term("low", "triangle", (0.0, 0.0, 1.0)),))
    return FuzzySystem("tiny", inputs=(x,))


def _checkpoint() -> Checkpoint:
    torch.manual_seed(3)
    weights = {"inputs.x.low.a": torch.randn(3)}
    optimizer = torch.optim.Adam([torch.nn.Parameter(torch.zeros(3))])
    return Checkpoint(
        system=_system(),
        config={"lr": 0.01, "targets": ["y"]},
        model_state=weights,
        optimizer_state=optimizer.state_dict(),
        rng_state=torch.get_rng_state(),
        epoch=7,
        best_state={k: v.clone() for k, v in weights.items()},
        best_loss=0.25,
        best_epoch=5,
        stale_epochs=2,
        history=[{"epoch": 1.0, "train": 0.5, "val": 0.4}],
        data_digest="abc",
        source="# rules\nsystem tiny\n",
        sample=torch.linspace(0, 1, 5, dtype=torch.float64).reshape(5, 1),
    )


class Gadget:
    """A class a malicious checkpoint would make the loader import and build."""

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (print, ("pwned",))


def test_round_trip_keeps_every_field(tmp_path: Path) -> None:
    original = _checkpoint()
    save_checkpoint(original, tmp_path / "last.pt")
    loaded = load_checkpoint(tmp_path)  # a run directory means its last.pt
    assert loaded.system == original.system
    assert loaded.epoch == 7 and loaded.best_epoch == 5 and loaded.stale_epochs == 2
    assert loaded.config == original.config
    assert torch.equal(loaded.model_state["inputs.x.low.a"], original.model_state["inputs.x.low.a"])
    assert torch.equal(loaded.rng_state, original.rng_state)
    assert loaded.history == original.history
    assert loaded.source == original.source
    assert torch.equal(loaded.sample, original.sample)


def test_save_replaces_atomically_and_leaves_no_temp_files(tmp_path: Path) -> None:
    path = tmp_path / "run" / "last.pt"
    first = _checkpoint()
    save_checkpoint(first, path)
    first.epoch = 8
    save_checkpoint(first, path)
    assert load_checkpoint(path).epoch == 8
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]


def test_pickled_code_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    data = _checkpoint().to_data()
    data["config"] = {"payload": Gadget()}
    torch.save(data, path)
    with pytest.raises(FuzzcError, match="pickled code"):
        load_checkpoint(path)


def test_plain_pickle_with_custom_class_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    path.write_bytes(pickle.dumps({"format": "fuzzc-fit-checkpoint", "x": Gadget()}, protocol=2))
    with pytest.raises(FuzzcError, match="refusing"):
        load_checkpoint(path)


@pytest.mark.parametrize(
    ("content", "message"),
    [(b"", "not a readable"), (b"garbage bytes", "not a readable")],
)
def test_garbage_is_a_clear_error(tmp_path: Path, content: bytes, message: str) -> None:
    path = tmp_path / "bad.pt"
    path.write_bytes(content)
    with pytest.raises(FuzzcError, match=message):
        load_checkpoint(path)


def test_other_plain_data_is_not_a_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "weights.pt"
    torch.save({"w": torch.zeros(2)}, path)
    with pytest.raises(FuzzcError, match="not a fuzzc fit checkpoint"):
        load_checkpoint(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FuzzcError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "nope.pt")


UNREADABLE = "not a readable checkpoint (empty, truncated, or not a file `fuzzc fit` wrote)"


def _damaged(kind: str, path: Path) -> None:
    if kind == "empty":  # torch's EOFError has no message: the error used to end in "()"
        path.write_bytes(b"")
    elif kind == "text":  # used to escape as a KeyError traceback from torch's unpickler
        path.write_bytes(b"hello\n")
    elif kind == "truncated":  # used to carry torch's miniz paragraph
        save_checkpoint(_checkpoint(), path)
        path.write_bytes(path.read_bytes()[:300])
    elif kind == "plain pickle":  # used to leak torch's pickle-protocol UserWarning
        path.write_bytes(pickle.dumps({"format": "fuzzc-fit-checkpoint"}, protocol=4))
    elif kind == "other zip":
        import zipfile

        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("x", "y")


@pytest.mark.parametrize("kind", ["empty", "text", "truncated", "plain pickle", "other zip"])
def test_a_damaged_checkpoint_is_one_clean_line(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "last.pt"
    _damaged(kind, path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(FuzzcError) as error:
            load_checkpoint(path)
    assert str(error.value) == f"{path}: {UNREADABLE}"
    assert [str(w.message) for w in caught] == []


def test_malformed_fields_are_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "last.pt"
    data = _checkpoint().to_data()
    data["epoch"] = "seven"
    torch.save(data, path)
    with pytest.raises(FuzzcError, match="a damaged fuzzc fit checkpoint"):
        load_checkpoint(path)
