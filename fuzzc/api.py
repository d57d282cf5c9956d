"""The Python API in one place: what the CLI does, callable from code.

`from fuzzc.api import load_system, compile_system, fit, ...`: every public function of every
stage is importable from here, and only the stage a name comes from is imported when it is
first used, so `import fuzzc.api` stays cheap (no torch until something compiles).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# name -> the module that defines it, stage by stage.
_WHERE: dict[str, str] = {
    # the shared vocabulary
    "FuzzySystem": "fuzzc.ir",
    "FuzzcError": "fuzzc.errors",
    "CheckFailed": "fuzzc.errors",
    "Diagnostic": "fuzzc.errors",
    # language: text -> checked IR, and back
    "read_source": "fuzzc.language.source",
    "parse_text": "fuzzc.language.source",
    "check_system": "fuzzc.language.source",
    "load_system": "fuzzc.language.source",
    "to_text": "fuzzc.language.printer",
    # compiler: IR -> torch module, and artifacts
    "FuzzyModule": "fuzzc.compiler.compile",
    "compile_system": "fuzzc.compiler.compile",
    "save_artifact": "fuzzc.compiler.compile",
    "load_artifact": "fuzzc.compiler.compile",
    "count_parameters": "fuzzc.compiler.compile",
    # interop: other tools' formats, and conformance with fuzzylite
    "load": "fuzzc.interop",
    "read_text": "fuzzc.interop",
    "write_text": "fuzzc.interop",
    "import_system": "fuzzc.interop.convert",
    "export_system": "fuzzc.interop.convert",
    "conform_file": "fuzzc.interop.conform",
    "conform_dir": "fuzzc.interop.conform",
    # learning: parameters from data, and readable rules back out
    "fit": "fuzzc.learning.fit",
    "FitConfig": "fuzzc.learning.fit",
    "read_table": "fuzzc.learning.fit",
    "load_checkpoint": "fuzzc.learning.checkpoint",
    "save_checkpoint": "fuzzc.learning.checkpoint",
    "export_checkpoint": "fuzzc.learning.export",
    "export_text": "fuzzc.learning.export",
    "learned_system": "fuzzc.learning.export",
    "diff_systems": "fuzzc.learning.diff",
    "simplify": "fuzzc.learning.simplify",
    "write_comparison": "fuzzc.learning.plot_compare",
    # analysis: why a system decided, and what it provably does
    "explain": "fuzzc.analysis.explain",
    "Verifier": "fuzzc.analysis.verify",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'fuzzc.api' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:  # static checkers and IDEs see the real definitions
    from fuzzc.analysis.explain import explain  # noqa: F401
    from fuzzc.analysis.verify import Verifier  # noqa: F401
    from fuzzc.compiler.compile import (  # noqa: F401
        FuzzyModule,
        compile_system,
        count_parameters,
        load_artifact,
        save_artifact,
    )
    from fuzzc.errors import CheckFailed, Diagnostic, FuzzcError  # noqa: F401
    from fuzzc.interop import load, read_text, write_text  # noqa: F401
    from fuzzc.interop.conform import conform_dir, conform_file  # noqa: F401
    from fuzzc.interop.convert import export_system, import_system  # noqa: F401
    from fuzzc.ir import FuzzySystem  # noqa: F401
    from fuzzc.language.printer import to_text  # noqa: F401
    from fuzzc.language.source import (  # noqa: F401
        check_system,
        load_system,
        parse_text,
        read_source,
    )
    from fuzzc.learning.checkpoint import load_checkpoint, save_checkpoint  # noqa: F401
    from fuzzc.learning.diff import diff_systems  # noqa: F401
    from fuzzc.learning.export import export_checkpoint, export_text, learned_system  # noqa: F401
    from fuzzc.learning.fit import FitConfig, fit, read_table  # noqa: F401
    from fuzzc.learning.plot_compare import write_comparison  # noqa: F401
    from fuzzc.learning.simplify import simplify  # noqa: F401
