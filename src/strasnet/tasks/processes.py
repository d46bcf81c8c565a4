"""Runs that share their process (a stage of demo, protocol or cv fold; a job of ``fit -m``)
must not let Lightning start processes: its launcher would re-run the whole command line."""

from __future__ import annotations

import lightning as L

from strasnet.errors import UserError


class InProcessDevicesError(UserError, ValueError):
    """More than one device for a run that shares its process, with no launcher starting the others."""


def refuse_child_processes(trainer: L.Trainer) -> None:
    """Stop a run that shares its process with other runs (a stage of `strasnet demo`, of the
    protocol or of a cv fold; a job of `strasnet fit -m`) if Lightning would start processes.

    Lightning's subprocess launcher starts ranks > 0 by re-running this process's command line,
    which here is the whole job or multirun, not the run. Processes started by someone else
    (torchrun, SLURM's srun) each run the same job, and every stage's trainer joins.
    """
    env = getattr(trainer.strategy, "cluster_environment", None)
    if trainer.num_devices > 1 and not (env is not None and env.creates_processes_externally):
        raise InProcessDevicesError(
            f"trainer.devices={trainer.num_devices} in a run that shares its process (a stage of demo, protocol "
            "or cv fold; a job of fit -m): Lightning would re-run the whole command in every process; run it "
            "alone with `strasnet fit`, or start the processes with torchrun / srun (docs/results.md)"
        )
