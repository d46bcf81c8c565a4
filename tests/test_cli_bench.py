"""`strasnet bench ...`: every subcommand has its help, a bad option stops with a message before
any work, the command a report records, and the options' defaults are the benchmarks' own."""

from __future__ import annotations

import re

import pytest
import typer
from typer.testing import CliRunner

from strasnet.cli import app
from strasnet.cli.bench import STAGES, said

runner = CliRunner()
BENCHES = ["accuracy", "ceiling", "speed", "train-step", "uncertainty", "criteria", "mask-leak"]


def test_bench_help_lists_every_benchmark():
    res = runner.invoke(app, ["bench", "--help"])
    assert res.exit_code == 0, res.output
    for name in BENCHES:
        assert name in res.output


@pytest.mark.parametrize("name", BENCHES)
def test_each_benchmark_has_its_help(name):
    res = runner.invoke(app, ["bench", name, "--help"])
    assert res.exit_code == 0, res.output
    assert "Usage" in res.output and "--out" in res.output


@pytest.mark.parametrize("args, message", [
    (["accuracy", "--rerun", "nope"], "expected stages among physical"),
    (["accuracy", "--seeds", "zero"], "Invalid value for '--seeds': Input should be a valid integer"),
    (["ceiling", "--epochs", "0"], "--epochs"),
    (["criteria", "--runs", "r", "--name", "../elsewhere"], "a file name without folders"),
    (["uncertainty", "--data", "d"], "Missing option '--models'"),
    (["mask-leak", "--size", "64"], "--size"),
    (["speed", "--frobnicate"], "No such option"),
])
def test_a_bad_option_stops_with_a_message(args, message, tmp_path):
    res = runner.invoke(app, ["bench", *args])
    assert res.exit_code == 2, res.output
    assert message in re.sub(r"[\s│]+", " ", res.output), res.output  # the text inside typer's box


def test_the_recorded_command_names_the_options_given():
    """said(): `strasnet bench <name>` and each option whose value is not its default, a list
    option once per value, a flag by its name; --alongside is said apart."""
    seen = {}
    probe = typer.Typer()

    @probe.command()
    def step(ctx: typer.Context, sizes: list[str] = typer.Option(["64x80"], "--sizes"), rounds: int = typer.Option(5, "--rounds"),
             no_parts: bool = typer.Option(False, "--no-parts"), alongside: str = typer.Option(None, "--alongside")):
        seen["said"] = said(ctx)

    @probe.command()
    def other() -> None:  # two commands: the probe's name is a subcommand's, as under `strasnet bench`
        pass

    assert runner.invoke(probe, ["step", "--rounds", "1", "--sizes", "a", "--sizes", "b", "--no-parts",
                                 "--alongside", "x"]).exit_code == 0
    assert seen["said"] == "strasnet bench step --sizes a --sizes b --rounds 1 --no-parts"
    assert runner.invoke(probe, ["step", "--rounds", "5"]).exit_code == 0
    assert seen["said"] == "strasnet bench step"


def test_the_commands_defaults_are_the_benchmarks_own():
    """The CLI names its defaults without importing the benchmarks (a fast `--help`): they must
    be the modules' own."""
    from strasnet.bench.ceiling import NAME as CEILING
    from strasnet.bench.criteria_report import NAME as CRITERIA
    from strasnet.bench.mask_leak import DEFAULT_EXPANSIONS
    from strasnet.bench.mask_leak_report import NAME as LEAK
    from strasnet.bench.speed import REGRESSORS, WORK
    from strasnet.bench.speed_gemm import GEMM_N
    from strasnet.bench.speed_trained import EPOCHS, FRAMES
    from strasnet.bench.speed_train import SIZES
    from strasnet.cli import bench
    from strasnet.pipeline.protocol import FITS

    assert STAGES == FITS
    defaults = {name: {p.name: p.default for p in typer.main.get_command(bench.bench_app).commands[name].params}
                for name in BENCHES}
    assert defaults["ceiling"]["name"] == CEILING and defaults["criteria"]["name"] == CRITERIA
    assert defaults["mask-leak"]["name"] == LEAK and tuple(defaults["mask-leak"]["expansions"]) == DEFAULT_EXPANSIONS
    assert defaults["speed"]["regressors"] == ",".join(REGRESSORS) and defaults["speed"]["gemm_n"] == GEMM_N
    assert (defaults["speed"]["train_frames"], defaults["speed"]["train_epochs"], defaults["speed"]["work"]) == (
        FRAMES, EPOCHS, WORK)
    assert tuple(defaults["train-step"]["sizes"]) == tuple(f"{h}x{w}" for h, w in SIZES)
    assert defaults["train-step"]["gemm_n"] == GEMM_N
