"""The ``slam`` command line (typer + rich), one module per group of commands.

Each submodule adds its commands with ``register(app)``; ``server.cli`` adds ``slam serve``.
"""

from __future__ import annotations

import typer

from slamcore.cli import engine_cmds, eval_cmds, localize_cmds, log_cmds, map_cmds, sim_cmds

app = typer.Typer(
    name="slam",
    help="SLAM for indoor service robots: logs, maps, simulation, evaluation and replay.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

for _module in (log_cmds, map_cmds, sim_cmds, eval_cmds, engine_cmds, localize_cmds):
    _module.register(app)
