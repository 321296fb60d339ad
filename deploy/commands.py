"""Where sub-commands are registered; add one line per command module."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator

# (module, function, the commands it registers): the function takes argparse's subparsers object.
# The names let `pherocom COMMAND` import only COMMAND's module (tests/test_cli_startup.py checks them).
REGISTRY: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("pherocom.deploy.mass_cmd", "add_mass_commands", ("mass", "bench")),
    ("pherocom.deploy.swarm_cmd", "add_swarm_commands", ("swarm", "ctl", "bench-swarm", "robot", "_world", "_robot")),
    ("pherocom.deploy.host", "add_host_command", ("host",)),
    ("pherocom.tools.fidelity", "add_fidelity_commands", ("fidelity",)),
    ("pherocom.tools.study_degradation", "add_degradation_parser", ("degradation",)),
    ("pherocom.tools.sweep_cmd", "add_sweep_commands", ("sweep", "reproduce")),
    ("pherocom.tools.tune_cmd", "add_tune_commands", ("tune",)),
    ("pherocom.tools.study_cmd", "add_study_commands", ("study",)),
    ("pherocom.tools.viewer_cmd", "add_viewer_commands", ("view",)),
)


def registrations(command: str | None = None) -> Iterator[Callable]:
    """Every module's registration in order, or only the one that registers ``command``."""
    for mod, fn, names in REGISTRY:
        if command is None or command in names:
            yield getattr(importlib.import_module(mod), fn)


def is_known(command: str) -> bool:
    return any(command in names for _mod, _fn, names in REGISTRY)
