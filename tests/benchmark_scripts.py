"""A script of `benchmarks/` loaded as a module, so tests can call its functions."""

import importlib.util
import pathlib

BENCHMARKS = pathlib.Path(__file__).parents[1] / "benchmarks"


def load(name: str):
    """`benchmarks/NAME.py` as a module (its `main` is not run)."""
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
