"""The `uwpose` command: one subcommand per pipeline verb.

Each verb lives in its own module that exposes ``register(subparsers)``; those
modules import their heavy dependencies (torch, mlflow) inside their functions so
that ``uwpose --help`` stays fast. ``train`` and ``evaluate`` are Hydra apps: all
arguments after the verb are Hydra overrides (``uwpose train -m loss.beta=10,30``).
Input errors print one line naming the file and field and exit 2; set UWPOSE_DEBUG=1
for the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from uwpose import __version__

# verb -> module holding register(subparsers); order is the pipeline order.
VERBS = {
    "generate": "uwpose.generate",
    "ingest": "uwpose.ingest",
    "augment": "uwpose.augment",
    "normalise": "uwpose.normalise",
    "train": "uwpose.train",
    "evaluate": "uwpose.evaluate",
    "report": "uwpose.report",
    "compare": "uwpose.compare",
    "turbidity": "uwpose.turbidity",
    "predict": "uwpose.predict",
    "export": "uwpose.export",
}
HYDRA_VERBS = ("train", "evaluate")


class UserError(Exception):
    """An error caused by the user's input: printed without a traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uwpose",
        description="Underwater camera pose regression: generate, ingest, augment, "
        "normalise, train, evaluate, report. Run `uwpose VERB --help` for each verb.",
    )
    parser.add_argument("--version", action="version", version=f"uwpose {__version__}")
    subparsers = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    for verb, module in VERBS.items():
        if verb in HYDRA_VERBS:
            subparsers.add_parser(
                verb,
                help=f"{verb} (Hydra app: `uwpose {verb} --help` lists config groups)",
                add_help=False,
            )
        else:
            importlib.import_module(module).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in HYDRA_VERBS:
        from uwpose.config import config_dir

        try:
            config_dir()  # Hydra needs it before any override is read
        except FileNotFoundError as exc:
            print(f"uwpose {argv[0]}: error: {exc}", file=sys.stderr)
            return 2
        module = importlib.import_module(VERBS[argv[0]])
        sys.argv = [f"uwpose {argv[0]}", *argv[1:]]
        return module.hydra_entry()
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, ValueError, OSError) as exc:
        if os.environ.get("UWPOSE_DEBUG"):
            raise
        print(f"uwpose {args.verb}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
