"""Where training metrics go besides ``metrics.jsonl``: TensorBoard and Weights & Biases.

The names are the ones CleanRL and MORL-Baselines users know, passed through as the trainer
names them: ``charts/episodic_return``, ``charts/episodic_length``, ``losses/*``
(``approx_kl``, ``old_approx_kl``, ``explained_variance``, ...) every update,
``eval/hypervolume`` and ``eval/eum`` at each in-training evaluation
(``training.train(eval_every=..., evaluate=...)``). Vector metrics
(``charts/objective_rewards``) are logged one scalar per objective
(``charts/objective_rewards/0``, ...).

``make_trackers(["tensorboard", "wandb"], run_dir, ...)``: TensorBoard event files under
``RUN/tensorboard`` (``tensorboard --logdir RUN``); a W&B run under ``RUN/wandb``, *offline* by
default (nothing leaves the machine; ``wandb sync RUN/wandb/offline-run-*`` uploads later).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gpbppo.choices import check_choice

TRACKERS = ("tensorboard", "wandb")
WANDB_MODES = ("offline", "online", "disabled")


def scalars(row: dict) -> dict[str, float]:
    """A metrics row's numeric values as scalars; vectors split per component."""
    out = {}
    for name, value in row.items():
        if name in ("update", "step") or isinstance(value, str | bool) or value is None:
            continue
        array = np.asarray(value, float)
        if array.ndim == 0:
            out[name] = float(array)
        else:
            for i, v in enumerate(array.reshape(-1)):
                out[f"{name}/{i}"] = float(v)
    return out


class TensorBoardTracker:
    """Scalars to TensorBoard event files in ``logdir`` (``tensorboardX``)."""

    def __init__(self, logdir: str | Path):
        try:
            from tensorboardX import SummaryWriter
        except ImportError as err:
            raise ImportError(
                "TensorBoard logging needs tensorboardX: pip install 'gpbppo[log]'"
            ) from err
        self.logdir = Path(logdir)
        self.writer = SummaryWriter(str(self.logdir))

    def log(self, row: dict, step: int) -> None:
        for name, value in scalars(row).items():
            self.writer.add_scalar(name, value, step)

    def close(self) -> None:
        self.writer.flush()
        self.writer.close()


class WandbTracker:
    """One W&B run (offline unless ``mode="online"``) holding the config and every metric."""

    def __init__(self, run_dir: str | Path, config: dict, name: str, project: str, mode: str):
        check_choice(mode, WANDB_MODES, "wandb mode")
        try:
            import wandb
        except ImportError as err:
            raise ImportError("W&B logging needs wandb: pip install 'gpbppo[log]'") from err
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.run = wandb.init(
            project=project,
            name=name,
            config=config,
            dir=str(self.dir),
            mode=mode,
            reinit="create_new",
            settings=wandb.Settings(console="off", silent=True),
        )

    def log(self, row: dict, step: int) -> None:
        self.run.log({**scalars(row), "global_step": step}, step=step)

    def close(self) -> None:
        self.run.finish()


def make_trackers(
    kinds,
    run_dir: str | Path,
    config: dict,
    name: str,
    wandb_project: str = "gpbppo",
    wandb_mode: str = "offline",
) -> list:
    """The trackers named in ``kinds`` (any of ``TRACKERS``), writing under ``run_dir``."""
    trackers = []
    for kind in kinds or ():
        if kind == "tensorboard":
            trackers.append(TensorBoardTracker(Path(run_dir) / "tensorboard"))
        elif kind == "wandb":
            trackers.append(WandbTracker(run_dir, config, name, wandb_project, wandb_mode))
        else:
            raise ValueError(f"unknown tracker {kind!r} (known: {', '.join(TRACKERS)})")
    return trackers
