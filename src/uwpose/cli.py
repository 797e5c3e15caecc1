"""The `uwpose` command: one subcommand per pipeline verb.

Each verb lives in its own module that exposes ``register(subparsers)``; those
modules import their heavy dependencies (torch, mlflow) inside their functions so
that ``uwpose --help`` stays fast and runs on a base install without the training
stack (``uwpose[train]``; uwpose.extras). ``train`` and ``evaluate`` are Hydra apps: all
arguments after the verb are Hydra overrides (``uwpose train -m loss.beta=10,30``).
Every verb runs under one error policy (uwpose.entry): an input error prints one line
naming the file and field and exits 2 (UWPOSE_DEBUG=1 adds the traceback); any other
exception keeps its traceback and exits 1. The top-level flags ``-q`` and ``-v`` set
the logging of every verb (uwpose.log) and go before the verb, since a Hydra verb
takes every argument after it as an override: ``uwpose -q train ...``.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import logging
import sys
from pathlib import Path
from typing import NoReturn

from uwpose import __version__, entry, log

logger = logging.getLogger("uwpose.cli")  # __name__ is __main__ under python -m

# verb -> module holding register(subparsers); order is the pipeline order.
VERBS = {
    "generate": "uwpose.generate",
    "ingest": "uwpose.ingest",
    "augment": "uwpose.augment",
    "synthesize": "uwpose.synthesize",
    "normalise": "uwpose.normalise",
    "baselines": "uwpose.baselines_stage",
    "train": "uwpose.train",
    "evaluate": "uwpose.evaluate",
    "report": "uwpose.report",
    "compare": "uwpose.compare",
    "turbidity": "uwpose.turbidity",
    "fuse": "uwpose.fuse_stage",
    "novel_views": "uwpose.novel_views",
    "predict": "uwpose.predict",
    "export": "uwpose.export",
}
HYDRA_VERBS = ("train", "evaluate")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uwpose",
        description="Underwater camera pose regression: generate, ingest, augment, "
        "normalise, train, evaluate, report. Run `uwpose VERB --help` for each verb.",
        epilog="-q and -v go before the verb (`uwpose -q train ...`): train and evaluate "
        "take every argument after the verb as a Hydra override. Messages go to stderr; "
        "those of train and evaluate to Hydra's console (stdout) and <run dir>/<verb>.log, "
        f"which keeps info under -q. {log.LEVEL_ENV}=DEBUG|INFO|WARNING|ERROR sets the "
        "level when neither flag is given.",
    )
    parser.add_argument("--version", action="version", version=f"uwpose {__version__}")
    loudness = parser.add_mutually_exclusive_group()
    loudness.add_argument(
        "-q", "--quiet", action="store_true", help="warnings and errors only, no progress bars"
    )
    loudness.add_argument("-v", "--verbose", action="store_true", help="debug messages too")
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
    # The top-level flags take no values: the verb is the first word that is no flag.
    at = next((i for i, arg in enumerate(argv) if not arg.startswith("-")), len(argv))
    hydra = at < len(argv) and argv[at] in HYDRA_VERBS
    args = build_parser().parse_args(argv[: at + 1] if hydra else argv)
    overrides = argv[at + 1 :] if hydra else None
    return entry.run(args.verb, lambda: _run_verb(args, overrides))


def _run_verb(args: argparse.Namespace, overrides: list[str] | None) -> int:
    """An argparse verb, or with ``overrides`` a Hydra app, under the chosen logging."""
    level = log.requested_level(args.quiet, args.verbose)
    with log.configured(level, hydra=overrides is not None):
        where = Path(__file__).parent  # which copy runs: a clone's src or an installed one
        logger.debug(f"uwpose {__version__} ({where}): {args.verb}")
        if overrides is None:
            return args.func(args)
        module = importlib.import_module(VERBS[args.verb])
        sys.argv = [f"uwpose {args.verb}", *overrides]
        return module.hydra_entry()  # entry.run_hydra: the same policy


def console() -> NoReturn:
    """The ``uwpose`` command (and ``python -m uwpose.cli``): main(), then the exit.

    The interpreter's exit ends in a garbage collection over every object torch,
    Lightning and MLflow created at import, which frozen objects skip: 1.7 s -> 0.3 s
    after those imports on a 2-core CPU (docs/performance.md, "The exit"). By the time main
    returns, the verb has closed what it wrote (atomic files, MLflow runs), and the atexit
    handlers (logging's flush, temporary folders) still run. In-process callers (the
    tests) call main(), which leaves their garbage collector alone."""
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    console()
