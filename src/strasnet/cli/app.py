"""The `strasnet` Typer application and what its commands share (the subcommands register on it
from ``strasnet.cli`` and ``strasnet.cli.inference``)."""

from __future__ import annotations

import os

import typer

from strasnet.console import VERBOSE_ENV, route_to_log

app = typer.Typer(
    name="strasnet",
    help="Self-supervised 3-D pose regression of flexible surgical instruments "
    "(the kinematic bottleneck of Sestini et al., RA-L 2021).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Hydra parses these itself: typer must pass unknown options and extra arguments through.
HYDRA_CONTEXT = {"allow_extra_args": True, "ignore_unknown_options": True}


def parse_size(size: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"--size must look like HxW (e.g. 96x128), got '{size}'")
    if h <= 0 or w <= 0:
        raise typer.BadParameter(f"--size must be positive, got '{size}'")
    return h, w


@app.callback()
def _options(
    debug: bool = typer.Option(False, "--debug", help="Show the traceback of every error (or STRASNET_DEBUG=1)."),
    verbose: bool = typer.Option(False, "--verbose", help="Show every warning and Lightning's lines on the console "
                                 "too (or STRASNET_VERBOSE=1); a run's train.log has them either way."),
) -> None:
    if debug:
        os.environ["STRASNET_DEBUG"] = "1"
    if verbose:
        os.environ[VERBOSE_ENV] = "1"
    route_to_log()
