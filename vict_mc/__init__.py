"""vict-mc: the VICT vehicle-track interaction model (Zhai & Cai 1997) as a batched
Monte-Carlo study framework.

The Python interface (:mod:`vict_mc.api`)::

    import vict_mc as vm
    study = vm.load_study("studies/quickstart.toml").with_values({"study.instances": 4})
    sim = vm.simulate(study, instance=0)     # .metrics, .histories, .supports
    table = vm.run(study, out="runs/q")      # the instances as a DataFrame
    run = vm.open_run("runs/q")              # .instances, .supports, .histories, .study, .reliability
    vm.report(run, out="reports/q")

Its names load on first use, so that ``import vict_mc`` (and the command line) starts without
the engine.
"""

from typing import Any

_API = {
    "load_study": "design.study", "Study": "design.study", "StudyError": "design.study", "ParameterError": "errors",
    "RunError": "errors", "describe": "api", "simulate": "api", "Simulation": "api", "run": "api",
    "open_run": "api", "Run": "api", "report": "api", "model_function": "api",
}  # fmt: skip
__all__ = ["__version__", *_API]


def _installed_version() -> str:
    """The version of the installed distribution (pyproject.toml's, the one place it is written);
    a source tree put on ``sys.path`` without being installed says ``0+unknown``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vict-mc")
    except PackageNotFoundError:
        return "0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":  # on first use: importlib.metadata costs more than the rest of this import
        globals()["__version__"] = _installed_version()
        return globals()["__version__"]
    if name in _API:
        import importlib

        return getattr(importlib.import_module(f".{_API[name]}", __name__), name)
    raise AttributeError(f"module 'vict_mc' has no attribute {name!r}")
