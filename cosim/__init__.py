"""l1-pneumatic-cosim: an electropneumatic actuator and its L1 fuzzy adaptive position controller
as FMUs, and the fmpy co-simulation master that runs them together.

    from l1_pneumatic_cosim import Scenario, run_closed_loop
    result = run_closed_loop("l1", Scenario(trajectory="0.4pi"), overrides={"plant.M": 25.0})

The packages, bottom up (each imports only those below it): l1_pneumatic_cosim.errors, l1_pneumatic_cosim.cache,
l1_pneumatic_cosim.recording, l1_pneumatic_cosim.argtypes; l1_pneumatic_cosim.figure; l1_pneumatic_cosim.compiler; l1_pneumatic_cosim.fmu (interface, build, FMU folder, validation); l1_pneumatic_cosim.master (fmpy
instances, call order, the master, its C kernel); l1_pneumatic_cosim.loop (the closed loop, defined once);
l1_pneumatic_cosim.report, l1_pneumatic_cosim.sweep, l1_pneumatic_cosim.exchange (run/paper outputs, sweeps, SSP and cross-check);
l1_pneumatic_cosim.study and l1_pneumatic_cosim.tools (research and measuring tools, used by the command line only);
l1_pneumatic_cosim.cli.

`import l1_pneumatic_cosim` loads nothing else: each public name below is imported on first use.
"""
from __future__ import annotations

import importlib

#: public name -> (module, attribute)
_PUBLIC = {
    "CosimError": ("l1_pneumatic_cosim.errors", "CosimError"),
    "ensure_fmus": ("l1_pneumatic_cosim.fmu.store", "ensure_fmus"),
    "CONTROLLERS": ("l1_pneumatic_cosim.loop.controllers", "CONTROLLERS"),
    "RunRequest": ("l1_pneumatic_cosim.loop.request", "RunRequest"),
    "RunResult": ("l1_pneumatic_cosim.loop.closed_loop", "RunResult"),
    "Scenario": ("l1_pneumatic_cosim.loop.scenario", "Scenario"),
    "closed_loop": ("l1_pneumatic_cosim.loop.closed_loop", "closed_loop"),
    "run_closed_loop": ("l1_pneumatic_cosim.loop.closed_loop", "run_closed_loop"),
    "CoSimulation": ("l1_pneumatic_cosim.master.cosimulation", "CoSimulation"),
}

__all__ = ["__version__", "build_fmus", *_PUBLIC]


def build_fmus(out_dir=None, **options) -> list:
    """Compiles the three models in FMI 2.0 and 3.0: out_dir/<Name>.fmu and out_dir/fmi3/<Name>.fmu.
    out_dir defaults to $COSIM_FMU_DIR, else ~/.cache/l1-pneumatic-cosim/fmus (l1_pneumatic_cosim.fmu.store.build_dir:
    the FMU folder of every command and run_closed_loop, unless the installation has packaged
    FMUs, which are never rebuilt). options: those of l1_pneumatic_cosim.fmu.build.build_all
    (cc, sanitize, win64, log, fmi_versions). Returns the built FMUs (path, guid, compiler_output).
    Raises l1_pneumatic_cosim.fmu.build.BuildError (a CosimError) when a model does not compile."""
    from l1_pneumatic_cosim.fmu.build import build_all
    from l1_pneumatic_cosim.fmu.store import build_dir
    return build_all(build_dir(out_dir), **options)


def __getattr__(name: str):
    if name == "__version__":
        from l1_pneumatic_cosim.recording import project_version
        return project_version()
    try:
        module, attribute = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'l1_pneumatic_cosim' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value            # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
