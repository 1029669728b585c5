"""Training throughput of the presets' networks: env steps/s of GPB PPO with the thesis' network,
the ``aligned`` preset's, and ``aligned`` with its egocentric view folded 2 x 2 into the
channels (``space_to_depth=2``), without the egocentric view, with two self-attention blocks
over the grid's cells (``attention_layers=2``), averaged over the grid's symmetries
(``symmetry=flips``, 4 copies; ``symmetry=dihedral``, 8), or trained on transitions mapped by
them (``sample_symmetry=dihedral``), or with bf16 operands (``precision=bf16``), each with its
ratio to ``aligned`` in the same invocation, and XLA's FLOPs per training step.

Usage: python benchmarks/preset_throughput.py [--env gather-2obj gather-3obj] [--updates 8]
           [--repeats 3] [--variants NAME ...]

Why: the egocentric view convolves a (2H - 1, 2W - 1) grid, so ``aligned`` trains several times
slower than the thesis' network; folding the view's cells into channels is lossless and
divides the cells the trunk sees by four; attention costs the square of the cells it relates
(the grid's own, 64 on gather-2obj and 100 on gather-3obj); the average over the symmetries
runs the network on |G| copies of each grid, the mapped transitions only map each grid once
per epoch. Each figure is the best of
``--repeats`` timed calls of ``--updates`` updates, compilation excluded.
"""

from __future__ import annotations

import argparse

from common import compare_training, load_average, machine

# name -> (preset, changes over it)
VARIANTS = {
    "thesis": ("thesis", {}),
    "aligned": ("aligned", {}),
    "aligned, space_to_depth=2": ("aligned", {"space_to_depth": 2}),
    "aligned, egocentric off": ("aligned", {"egocentric": False}),
    "aligned, attention_layers=2": ("aligned", {"attention_layers": 2}),
    "aligned, symmetry=flips": ("aligned", {"symmetry": "flips"}),
    "aligned, symmetry=dihedral": ("aligned", {"symmetry": "dihedral"}),
    "aligned, sample_symmetry=dihedral": ("aligned", {"sample_symmetry": "dihedral"}),
    "aligned, precision=bf16": ("aligned", {"precision": "bf16"}),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["gather-2obj", "gather-3obj"])
    parser.add_argument("--updates", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--variants",
        nargs="+",
        choices=list(VARIANTS),
        default=list(VARIANTS),
        metavar="NAME",
        help=f"time only these (default all: {', '.join(VARIANTS)}); 'aligned' is the base",
    )
    args = parser.parse_args()
    variants = {name: VARIANTS[name] for name in dict.fromkeys(["aligned", *args.variants])}
    print(machine())
    print(f"load before: {load_average()}")
    compare_training(args.env, variants, "aligned", lambda config: args.updates, args.repeats)
    print(f"load after: {load_average()}")


if __name__ == "__main__":
    main()
