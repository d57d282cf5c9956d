"""Training checkpoints: plain data only, written atomically, loaded without running pickled code.

A checkpoint holds everything a fit needs to continue exactly where it stopped: the IR it was
compiled from (as plain data, via `serialize`), the module's and the optimizer's state dicts,
the RNG states, the epoch, the best-so-far parameters and the early-stopping counter. Everything
is tensors, numbers, strings, lists, tuples and dicts, so `torch.load(weights_only=True)` restores
it; a file that needs pickled classes is refused with a clear error instead of being executed.
"""

from __future__ import annotations

import io
import pickle
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from fuzzc.compiler import serialize
from fuzzc.errors import FuzzcError
from fuzzc.files import write_atomic
from fuzzc.ir import FuzzySystem

FORMAT = "fuzzc-fit-checkpoint"
VERSION = 1
LAST = "last.pt"
SAMPLE_ROWS = 10_000


@dataclass
class Checkpoint:
    """The state of a fit between two epochs.

    `epoch` counts completed epochs. `best_state` holds the parameters with the lowest validation
    loss so far (`best_loss` at `best_epoch`); `stale_epochs` counts epochs since it improved, for
    early stopping. `config` is the fit's settings as plain data, so a resume can refuse a run
    whose settings changed; `data_digest` identifies the data set it was trained on.
    """

    system: FuzzySystem
    config: dict[str, Any]
    model_state: dict[str, torch.Tensor]
    optimizer_state: dict[str, Any]
    rng_state: torch.Tensor
    epoch: int
    best_state: dict[str, torch.Tensor]
    best_loss: float
    best_epoch: int
    stale_epochs: int = 0
    history: list[dict[str, float]] = field(default_factory=list)
    data_digest: str = ""
    finished: bool = False
    # For export: the .fz source (its comments go back into the learned file) and up to
    # SAMPLE_ROWS training inputs (to measure what rounding or simplifying costs, and rule use).
    source: str = ""
    sample: torch.Tensor | None = None
    # The compiled module's parameter layout: "packed" since 2026-12; files without the field
    # were written by the named layout, whose optimizer state cannot resume a packed module.
    layout: str = "packed"

    def to_data(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "system": serialize.system_to_data(self.system),
            "config": dict(self.config),
            "model_state": dict(self.model_state),
            "optimizer_state": self.optimizer_state,
            "rng_state": self.rng_state,
            "epoch": self.epoch,
            "best_state": dict(self.best_state),
            "best_loss": self.best_loss,
            "best_epoch": self.best_epoch,
            "stale_epochs": self.stale_epochs,
            "history": list(self.history),
            "data_digest": self.data_digest,
            "finished": self.finished,
            "source": self.source,
            "sample": self.sample,
            "layout": self.layout,
        }

    @classmethod
    def from_data(cls, data: Any, where: str = "checkpoint") -> Checkpoint:
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise FuzzcError(f"{where}: not a fuzzc fit checkpoint")
        if data.get("version") != VERSION:
            raise FuzzcError(
                f"{where}: checkpoint version {data.get('version')!r} is not supported "
                f"(this fuzzc reads version {VERSION})"
            )
        try:
            return cls(
                system=serialize.system_from_data(data["system"]),
                config=data["config"],
                model_state=data["model_state"],
                optimizer_state=data["optimizer_state"],
                rng_state=data["rng_state"],
                epoch=int(data["epoch"]),
                best_state=data["best_state"],
                best_loss=float(data["best_loss"]),
                best_epoch=int(data["best_epoch"]),
                stale_epochs=int(data["stale_epochs"]),
                history=list(data["history"]),
                data_digest=str(data["data_digest"]),
                finished=bool(data["finished"]),
                source=str(data.get("source", "")),
                sample=data.get("sample"),
                layout=str(data.get("layout", "named")),
            )
        except KeyError as err:
            raise FuzzcError(f"{where}: checkpoint lacks the field {err.args[0]!r}") from None
        except (TypeError, ValueError, AttributeError, FuzzcError):
            raise FuzzcError(
                f"{where}: a damaged fuzzc fit checkpoint (malformed fields)"
            ) from None


def save_checkpoint(checkpoint: Checkpoint, path: str | Path) -> None:
    """Write the checkpoint so that a kill at any moment leaves the previous one intact."""
    buffer = io.BytesIO()
    torch.save(checkpoint.to_data(), buffer)
    write_atomic(path, buffer.getvalue())


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint with `weights_only=True`; refuse anything that needs pickled code."""
    path = Path(path)
    if path.is_dir():
        path = path / LAST
    if not path.is_file():
        raise FuzzcError(f"{path}: no such checkpoint")
    try:
        # torch warns about pickle protocols of files it did not write; the error below says
        # what is wrong with such a file in one line instead.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        # weights_only refuses any global it does not know: such a file carries code or objects.
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(err))
        if found is None:
            raise FuzzcError(f"{path}: {_UNREADABLE}") from None
        raise FuzzcError(
            f"{path}: refusing to load a checkpoint that contains pickled code or objects "
            f"({found.group(1)})",
            hint="fuzzc checkpoints hold plain data only; this file did not come from `fuzzc fit`",
        ) from None
    except OSError as err:
        if err.strerror:  # the file itself could not be read (permissions, I/O)
            raise FuzzcError(f"{path}: cannot read: {err.strerror}") from None
        raise FuzzcError(f"{path}: {_UNREADABLE}") from None
    except Exception:  # torch's reader raises anything on a damaged file
        raise FuzzcError(f"{path}: {_UNREADABLE}") from None
    return Checkpoint.from_data(data, str(path))


# What torch's own messages (a zip-reader internal error, an empty `()`) mean to the user.
_UNREADABLE = "not a readable checkpoint (empty, truncated, or not a file `fuzzc fit` wrote)"
