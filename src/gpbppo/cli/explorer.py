"""``gpbppo explore``: serve the explorer page for a trained run (``gpbppo.explorer``)."""

from __future__ import annotations

import argparse

from gpbppo.cli.common import gathering_policy, port


def cmd_explore(args: argparse.Namespace) -> int:
    try:
        import uvicorn

        from gpbppo.explorer.app import create_app
    except ImportError as err:
        raise ValueError(
            f"the explorer needs FastAPI and uvicorn ({err.name} is missing): "
            'pip install "gpbppo[explorer]"'
        ) from err

    policy = gathering_policy(args.run, "gpbppo explore")
    if args.front is None:
        print("no --front results given: measuring a quick front first")
    app = create_app(policy, str(args.run), args.front)
    print(f"gpbppo explorer for {args.run} on http://{args.host}:{args.port}/ (Ctrl-C stops)")
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0


def add_parser(sub) -> None:
    """Add ``explore`` to the ``gpbppo`` subparsers."""
    e = sub.add_parser(
        "explore",
        help="serve a local page to choose a preference and watch the agent",
        description="Serve the explorer: a preference slider (K=2) or simplex (K=3), an "
        "episode played on the grid, the run's Pareto front, and the time- and "
        "region-shift scenarios.",
    )
    e.add_argument("run", help="GPB PPO run directory or checkpoint")
    e.add_argument("--port", type=port, default=8000)
    e.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)"
    )
    e.add_argument(
        "--front",
        default=None,
        metavar="FILE",
        help="front.csv from `gpbppo eval front` (default: measure a quick front at start-up)",
    )
    e.set_defaults(func=cmd_explore)
