"""The ``gpbppo`` argument parser: one subparser per command, ``--help`` on every one."""

from __future__ import annotations

import argparse

from gpbppo.cli import alignment, explorer, scale
from gpbppo.cli import commands as c
from gpbppo.preferences import SAMPLINGS


def _positive_int(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from err
    if value < 1 or value != float(text):
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from err
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gpbppo",
        description="Generalized Preference-Based PPO: one policy for any preference over "
        "objectives.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    q = sub.add_parser(
        "quickstart",
        help="train GPB PPO briefly on gather-2obj and evaluate it",
        description="Train GPB PPO on gather-2obj (a few minutes on 2 CPU cores) "
        "and print its return at the thesis' 10 preferences beside the ceiling.",
    )
    q.add_argument("--steps", type=_positive_int, default=500_000, help="training steps")
    q.add_argument("--num-envs", type=_positive_int, default=16, help="parallel environments")
    q.add_argument(
        "--lr",
        type=float,
        default=1e-3,
        help="initial learning rate (higher than Table A.1's 3e-4 for a short run)",
    )
    q.add_argument("--episodes", type=_positive_int, default=500, help="episodes per preference")
    q.add_argument("--seed", type=_seed, default=0)
    q.add_argument("--out", default="runs/quickstart", help="run directory")
    q.add_argument("--quiet", action="store_true", help="no progress bars")
    q.set_defaults(func=c.cmd_quickstart)

    t = sub.add_parser(
        "train",
        help="train GPB PPO (or standard PPO with --preference)",
        description="Train GPB PPO; with --preference, standard PPO at that fixed "
        "preference (the same trainer).",
    )
    t.add_argument(
        "--env",
        default="gather-2obj",
        help="environment id: gather-2obj, gather-3obj, deep-sea-treasure-v0, "
        "resource-gathering-v0 (JAX), or any MO-Gymnasium id such as four-room-v0 (host)",
    )
    t.add_argument(
        "--rollout",
        choices=["auto", "jax", "host"],
        default="auto",
        help="where the envs are stepped: compiled JAX, MO-Gymnasium on the host, or auto "
        "(JAX where the id has a JAX version)",
    )
    t.add_argument(
        "--steps", type=_positive_int, default=9_000_000, help="environment steps (accepts 9e6)"
    )
    t.add_argument("--seed", type=_seed, default=0)
    t.add_argument("--out", default=None, help="run directory of a new run (e.g. runs/NAME)")
    t.add_argument(
        "--resume",
        default=None,
        metavar="RUN",
        help="continue the run in this directory from its newest checkpoint",
    )
    t.add_argument(
        "--preference", default=None, help="fixed preference, e.g. 0.7,0.3: trains standard PPO"
    )
    t.add_argument(
        "--sampling",
        choices=SAMPLINGS,
        default="float",
        help="training preference granularity (GPB PPO)",
    )
    t.add_argument("--num-envs", type=_positive_int, default=16, help="parallel environments")
    t.add_argument("--lr", type=float, default=3e-4, help="initial learning rate")
    t.add_argument(
        "--set",
        action="append",
        metavar="FIELD=VALUE",
        help="any other config field, e.g. --set gamma=0.99 --set mlp_features=[64,64] "
        "(repeatable; values are JSON)",
    )
    t.add_argument(
        "--track",
        action="append",
        choices=["tensorboard", "wandb"],
        help="also log to TensorBoard (RUN/tensorboard) and/or Weights & Biases (RUN/wandb); "
        "repeatable",
    )
    t.add_argument("--wandb-project", default="gpbppo", help="W&B project name")
    t.add_argument(
        "--wandb-mode",
        choices=["offline", "online", "disabled"],
        default="offline",
        help="W&B mode: offline by default (sync later with `wandb sync`)",
    )
    t.add_argument(
        "--eval-every",
        type=int,
        default=0,
        metavar="UPDATES",
        help="evaluate every this many updates and log eval/hypervolume and eval/eum (0: off)",
    )
    t.add_argument(
        "--eval-weights", type=int, default=32, help="equally spaced weights per evaluation"
    )
    t.add_argument("--eval-episodes", type=int, default=5, help="episodes per weight")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=c.cmd_train)

    e = sub.add_parser(
        "evaluate",
        help="mean ± std of return and objective rewards (HV and EUM on MO-Gymnasium envs)",
        description="Evaluate a trained run at one or more preferences (default: "
        "the thesis' selected preferences). A run on a MO-Gymnasium environment (or a JAX "
        "port of one) is evaluated with MORL-Baselines' protocol instead: greedy episodes at "
        "equally spaced weights on the MO-Gymnasium env, the discounted front's hypervolume "
        "and expected utility, and their fractions of the known Pareto front's where "
        "MO-Gymnasium gives one.",
    )
    e.add_argument("run", help="run directory or checkpoint file")
    e.add_argument(
        "--preference",
        action="append",
        default=None,
        help="preference such as 0.7,0.3 (repeatable)",
    )
    e.add_argument(
        "--episodes",
        type=_positive_int,
        default=None,
        help="episodes per preference (default 1000; 5 per weight on MO-Gymnasium envs)",
    )
    e.add_argument("--weights", type=_positive_int, default=100, help="MO-Gymnasium envs: weights")
    e.add_argument("--gamma", type=float, default=0.99, help="MO-Gymnasium envs: discount")
    e.add_argument(
        "--ref-point",
        default=None,
        help="MO-Gymnasium envs: hypervolume reference point, e.g. 0,-25 (default: stated "
        "per environment)",
    )
    e.add_argument("--seed", type=_seed, default=0)
    e.add_argument("--greedy", action="store_true", help="take the most likely action")
    e.add_argument("--json", action="store_true", help="print JSON instead of a table")
    e.set_defaults(func=c.cmd_evaluate)

    p = sub.add_parser(
        "play",
        help="play one episode in the terminal (and save a GIF)",
        description="Play one episode with a trained policy at a preference.",
    )
    p.add_argument("run", help="run directory or checkpoint file")
    p.add_argument("--preference", required=True, help="preference such as 0.7,0.3")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--greedy", action="store_true", help="take the most likely action")
    p.add_argument("--gif", default=None, help="save the episode as an animated GIF")
    p.add_argument("--delay", type=float, default=0.0, help="seconds between printed frames")
    p.add_argument("--quiet", action="store_true", help="print only the summary")
    p.set_defaults(func=c.cmd_play)

    ev = sub.add_parser(
        "eval",
        help="run one evaluation protocol (the thesis' five of SPEC §4, or preference inference)",
        description="Run one of the five evaluation protocols of the thesis, or the preference-"
        "inference study; results files "
        "(CSV + JSON) go to --out.",
    )
    protocols = ev.add_subparsers(dest="protocol", required=True, metavar="PROTOCOL")
    specs = {
        "front": ("Pareto front over the 0.01 grid + hypervolume, EU, sparsity", 100),
        "compare": ("GPB PPO vs standard PPO at the selected preferences", 1000),
        "granularity": ("models trained with different sampling granularities", 100),
        "time-shift": ("preference changing every P steps inside an episode", 200),
        "region-shift": ("region preferences with look-ahead rollouts", 200),
        "infer": ("preference inference error against the number of demonstrations", 50),
    }
    for name, (text, episodes) in specs.items():
        e2 = protocols.add_parser(name, help=text, description=text)
        if name != "granularity":
            e2.add_argument("run", help="GPB PPO run directory or checkpoint")
        else:
            e2.add_argument(
                "--model",
                action="append",
                required=True,
                metavar="NAME=RUN",
                help="a model to compare, e.g. float=runs/gpb (repeatable)",
            )
        if name in ("compare", "time-shift", "infer"):
            e2.add_argument(
                "--ppo",
                action="append",
                default=None,
                metavar="RUN",
                help="standard PPO run (repeatable; keyed by its preference)",
            )
        if name == "region-shift":
            e2.add_argument(
                "--lookahead",
                type=_positive_int,
                nargs="+",
                default=[1, 5, 10, 15],
                help="look-ahead lengths L",
            )
            e2.add_argument("--rollouts", type=_positive_int, default=5, help="rollouts M")
        if name == "infer":
            e2.add_argument(
                "--counts",
                type=_positive_int,
                nargs="+",
                default=[1, 2, 5, 10, 50],
                help="numbers of demonstration episodes to infer from",
            )
        e2.add_argument("--episodes", type=_positive_int, default=episodes)
        e2.add_argument("--seed", type=_seed, default=0)
        e2.add_argument("--out", required=True, help="results directory")
        e2.set_defaults(func=c.cmd_eval)

    alignment.add_parsers(sub, _positive_int, _seed)
    explorer.add_parser(sub, _positive_int)
    scale.add_parser(sub, _positive_int, _seed)

    r = sub.add_parser(
        "reproduce",
        help="train every model of a thesis experiment, run all protocols, write report.md",
        description="Reproduce exp1 (gather-2obj) or exp2 (gather-3obj): models, "
        "the five protocols, figures and DIR/report.md. Rerun with the same --out "
        "to resume.",
    )
    r.add_argument("experiment", choices=["exp1", "exp2"])
    r.add_argument("--out", required=True, help="study directory")
    r.add_argument(
        "--budget",
        choices=["small", "full"],
        default="small",
        help="small: minutes on 2 cores; full: the thesis' Table A.1 budget",
    )
    r.add_argument("--seed", type=_seed, default=0)
    r.add_argument(
        "--eval-blocks",
        type=_positive_int,
        default=1,
        help="split the front's 0.01-grid evaluation into this many tasks",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    scale.add_backend_options(r, _positive_int)
    r.set_defaults(func=c.cmd_reproduce)

    rp = sub.add_parser(
        "report",
        help="draw DIR/report.md and figures from DIR/results",
        description="Write DIR/report.md and DIR/figures/ from the results files "
        "in DIR/results (a section for each protocol found).",
    )
    rp.add_argument("dir", help="directory holding results/ (e.g. the --out of reproduce)")
    rp.add_argument("--env", default="gather-2obj", help="environment id (for thesis figures)")
    rp.add_argument("--title", default=None)
    rp.add_argument("--note", action="append", default=None, help="a line under the title")
    rp.set_defaults(func=c.cmd_report)
    return parser
