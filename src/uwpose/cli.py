"""The `uwpose` command: one subcommand per pipeline verb.

Each verb lives in its own module that exposes ``register(subparsers)``; those
modules import their heavy dependencies (torch, mlflow) inside their functions so
that ``uwpose --help`` stays fast and runs on a base install without the training
stack (``uwpose[train]``; uwpose.extras). ``train`` and ``evaluate`` are Hydra apps: all
arguments after the verb are Hydra overrides (``uwpose train -m loss.beta=10,30``).
Every verb runs under one error policy (uwpose.entry): an input error prints one line
naming the file and field and exits 2 (UWPOSE_DEBUG=1 adds the traceback); any other
exception keeps its traceback and exits 1.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from uwpose import __version__, entry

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
        verb = argv[0]
        sys.argv = [f"uwpose {verb}", *argv[1:]]
        # The import under the policy too: without the training stack it is an input error.
        # hydra_entry runs entry.run_hydra: the same policy.
        return entry.run(verb, lambda: importlib.import_module(VERBS[verb]).hydra_entry())
    args = build_parser().parse_args(argv)
    return entry.run(args.verb, lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
