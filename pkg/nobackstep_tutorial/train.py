"""Regenerate the learned operators in ``data/``: ``python -m nobackstep_tutorial.train NAME``.

Each name maps to a training function ``train(data_dir: Path | None) -> Path`` that builds its
data set from a fixed seed, trains, evaluates on held-out data and writes ``NAME.pt`` and
``NAME.json`` with :func:`nobackstep_tutorial.pretrained.save_pretrained`. Run it on the
CPU; the metadata records the time it took and the machine.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

# name -> "module:function" (relative to this package); each operator adds its own entry.
TRAINERS: dict[str, str] = {
    "beta_to_k": "training:train_beta_to_k",
}


def run(name: str, data_dir: Path | None = None) -> Path:
    """Train the operator ``name`` and write it to ``data_dir`` (default ``data/``).

    Raises
    ------
    ValueError
        For an unknown name.
    """
    if name not in TRAINERS:
        raise ValueError(f"unknown operator {name!r}; choose one of {', '.join(sorted(TRAINERS))}")
    module, function = TRAINERS[name].split(":")
    trainer = getattr(importlib.import_module(f"{__package__}.{module}"), function)
    return trainer(data_dir)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m nobackstep_tutorial.train", description=__doc__
    )
    parser.add_argument(
        "names", nargs="+", help=f"operators to train: {', '.join(sorted(TRAINERS))}"
    )
    parser.add_argument(
        "--data-dir", type=Path, default=None, help="folder to write (default data/)"
    )
    args = parser.parse_args(argv)
    for name in args.names:
        print("wrote", run(name, args.data_dir))


if __name__ == "__main__":
    main()
