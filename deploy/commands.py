"""Where sub-commands are registered; add one line per command module."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator

# (module, function): the function takes argparse's subparsers object.
REGISTRY: tuple[tuple[str, str], ...] = (
    ("pherocom.deploy.mass_cmd", "add_mass_commands"),
    ("pherocom.deploy.swarm_cmd", "add_swarm_commands"),
    ("pherocom.deploy.host", "add_host_command"),
    ("pherocom.tools.fidelity", "add_fidelity_commands"),
    ("pherocom.tools.study_degradation", "add_degradation_parser"),
    ("pherocom.tools.sweep_cmd", "add_sweep_commands"),
    ("pherocom.tools.tune_cmd", "add_tune_commands"),
    ("pherocom.tools.study_cmd", "add_study_commands"),
    ("pherocom.tools.viewer_cmd", "add_viewer_commands"),
)


def registrations() -> Iterator[Callable]:
    for mod, fn in REGISTRY:
        yield getattr(importlib.import_module(mod), fn)
