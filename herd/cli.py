"""`herd`: the command line of the herding ground-control service (entry point ``herd.cli:app``).

The commands live in herd/commands/, one module each; this module only assembles them.
"""
from __future__ import annotations

import typer

from herd.commands.demo import demo
from herd.commands.evaluate import evaluate
from herd.commands.layouts import layouts
from herd.commands.missions import export, missions, score
from herd.commands.mocap import mocap
from herd.commands.plan import plan
from herd.commands.relay import relay
from herd.commands.serve import serve
from herd.commands.tune import tune
from sim.cli import sim

app = typer.Typer(
    help="Ground-control service for single-agent indirect herding: plan a target path, "
         "fly a herder drone to push the target along it, score the run.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# In this order in `herd --help`.
app.command("plan")(plan)
app.command("demo")(demo)
app.command("sim")(sim)
app.command("mocap")(mocap)
app.command("missions")(missions)
app.command("score")(score)
app.command("export")(export)
app.command("evaluate")(evaluate)
app.add_typer(layouts, name="layouts")
app.command("tune")(tune)
app.command("serve")(serve)
app.command("relay")(relay)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
